"""Sensor models of the simulated LAURON III: encoders, foot forces, IMU, laser and IR ranges.

Each function takes the planned walk, the sample times and a seeded numpy Generator, and returns
arrays for all samples at once. Noise figures come from ``config.sim`` (encoders, forces, IMU)
and ``config.sensors`` (laser and IR), see docs/simulator.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES, RangeSensorConfig, SimConfig
from aigtool.errors import AigtoolError
from aigtool.robot import RobotModel
from aigtool.robot.head import head_aim, head_beams
from aigtool.sim.gait import GRAVITY_MPS2, BodyState, WalkPlan

F64 = NDArray[np.float64]

__all__ = ["LASER_FOV_RAD", "IR_FOV_RAD", "GLARE_TERRAINS", "Calibration", "Glare",
           "calibration_error", "glare_for",
           "RangeDraws", "RangeReadings", "foot_forces",
           "head_scan", "imu_readings", "joint_angles", "quantize", "range_draws",
           "range_readings", "range_noise_sigma"]

LASER_FOV_RAD = 0.002
"""Divergence of the laser spot, written into sensor_msgs/Range.field_of_view."""
IR_FOV_RAD = 0.05
"""Opening angle of the IR sensor's beam."""


def quantize(values: F64, step: float) -> F64:
    """Return `values` rounded to the nearest multiple of `step` (an encoder's resolution)."""
    return np.rint(values / step) * step


def head_scan(tau_s: F64, plan: WalkPlan, sim: SimConfig) -> tuple[F64, F64]:
    """Return the head's pan and tilt (radians, shape (N,)) at times since the start.

    The head sweeps the laser along a line `scan_distance_m` in front of the pan axis across
    +-`scan_half_width_m`, with a sinusoidal left-right-left motion of period `scan_period_s`,
    aiming at the nominal ground (z = -body_height in base_link): paper IV, "scanning the
    ground approximately 40 cm in front of the robot's head".
    """
    head = plan.model.head
    n = tau_s.shape[0]
    target = np.empty((n, 3))
    target[:, 0] = head.mount_m[0] + sim.scan_distance_m
    target[:, 1] = head.mount_m[1] + sim.scan_half_width_m * np.sin(
        2 * math.pi * tau_s / sim.scan_period_s)
    target[:, 2] = -plan.model.body_height_m
    pan, tilt, ok = head_aim(target, head)
    if not np.all(ok):
        raise AigtoolError("simulate: the scan line (sim.scan_distance_m, "
                           "sim.scan_half_width_m) is outside the head's reach "
                           "(robot.head limits)")
    return pan, tilt


@dataclass(frozen=True)
class Calibration:
    """How the true robot differs from its configuration (kinematic calibration error).

    Attributes
    ----------
    model : RobotModel
        The true geometry: every leg's coxa, femur and tibia off by a length drawn once.
    joint_offset_rad : ndarray, shape (6, 3)
        Each encoder's zero error: it reads the true joint angle plus this.
    """

    model: RobotModel
    joint_offset_rad: F64


def calibration_error(model: RobotModel, sim: SimConfig, rng: np.random.Generator
                      ) -> Calibration:
    """Return the true robot of a run: link lengths and encoder zeros drawn once (`rng`).

    Standard deviations ``sim.link_error_m`` per link and leg, ``sim.joint_offset_rad`` per
    joint; the pipeline computes the feet with the configured geometry, as a robot whose
    calibration is that far off does.
    """
    n = len(model.legs)
    dl = rng.normal(0.0, sim.link_error_m, (n, 3))
    offset = rng.normal(0.0, sim.joint_offset_rad, (n, 3))
    legs = tuple(replace(leg, coxa_m=leg.coxa_m + dl[i, 0], femur_m=leg.femur_m + dl[i, 1],
                         tibia_m=leg.tibia_m + dl[i, 2]) for i, leg in enumerate(model.legs))
    return Calibration(replace(model, legs=legs), offset)


def joint_angles(plan: WalkPlan, tau_s: F64, body: BodyState, feet_world_m: F64,
                 calibration: Calibration | None = None) -> F64:
    """Return the 18 leg encoder angles (N, 6, 3) that put the soles where the walk has them.

    With a `calibration`, the true robot's geometry puts them there and each encoder reads
    its joint's angle plus its zero error; without, the configured robot, read exactly.

    Raises
    ------
    AigtoolError
        A foot is out of its leg's reach or a joint would leave its limits (the message names
        the leg and the time); the geometry in ``config.robot`` cannot walk this terrain.
    """
    rel = feet_world_m - body.position_m[:, None, :]
    feet_body = np.einsum("nji,nkj->nki", body.rotation, rel)
    model = plan.model if calibration is None else calibration.model
    angles, ok = model.feet_ik(feet_body)
    if not np.all(ok):
        n, leg = np.argwhere(~ok)[0]
        raise AigtoolError(
            f"simulate: leg {LEG_NAMES[leg]} cannot reach its foot at t = {tau_s[n]:.3f} s "
            f"(foot at {np.round(feet_body[n, leg], 3).tolist()} m in base_link); check "
            "robot.coxa_m/femur_m/tibia_m, the joint limits and robot.body_height_m")
    return angles if calibration is None else angles + calibration.joint_offset_rad[None]


def foot_forces(plan: WalkPlan, tau_s: F64, body: BodyState, stance: NDArray[np.bool_],
                sim: SimConfig, rng: np.random.Generator) -> F64:
    """Return the foot sensors' force readings (N, 6, 3) in newtons.

    The force is the one the ground exerts on the foot, in the frame `{leg}_foot` (origin at
    the sole, axes parallel to base_link). The stance feet share the body's inertial and
    weight load ``m (a - g)`` equally, each ramped in over 40 ms after touch-down and out
    before lift-off; a swinging foot reads zero. Every axis has Gaussian noise of
    `force_noise_n`.
    """
    weights = plan.load_weights(tau_s, stance)                       # (N, 6)
    total_world = plan.model.mass_kg * (body.acceleration_mps2
                                        + np.array([0.0, 0.0, GRAVITY_MPS2]))
    total_body = np.einsum("nji,nj->ni", body.rotation, total_world)  # R^T f
    forces = weights[:, :, None] * total_body[:, None, :]
    return forces + rng.normal(0.0, sim.force_noise_n, forces.shape)


def imu_readings(body: BodyState, sim: SimConfig, rng: np.random.Generator
                 ) -> tuple[F64, F64]:
    """Return gyro (rad/s) and accelerometer (m/s^2) readings, each (N, 3), in imu_link.

    imu_link has base_link's axes. The accelerometer measures the specific force
    ``R^T (a_imu - g)`` of its mount point (so +9.81 on z at rest), the gyro the body's angular
    velocity; each axis has a constant bias drawn once per run and white noise.
    """
    gyro_bias = rng.normal(0.0, sim.gyro_bias_rps, 3)
    acc_bias = rng.normal(0.0, sim.accel_bias_mps2, 3)
    n = body.position_m.shape[0]
    specific = body.imu_acceleration_mps2 + np.array([0.0, 0.0, GRAVITY_MPS2])
    acc = np.einsum("nji,nj->ni", body.rotation, specific)
    gyro = body.angular_velocity_rps + gyro_bias + rng.normal(0.0, sim.gyro_noise_rps, (n, 3))
    acc = acc + acc_bias + rng.normal(0.0, sim.accel_noise_mps2, (n, 3))
    return gyro, acc


def range_noise_sigma(range_m: F64, sensor: RangeSensorConfig) -> F64:
    """Return the reading's standard deviation: linear from noise_min at min range to noise_max.

    Matches the laser's datasheet resolution (paper II: 0.5 cm near, 3 cm at 5 m).
    """
    span = max(sensor.max_range_m - sensor.min_range_m, 1e-12)
    frac = np.clip((range_m - sensor.min_range_m) / span, 0.0, 1.0)
    return sensor.noise_min_m + (sensor.noise_max_m - sensor.noise_min_m) * frac


@dataclass(frozen=True)
class RangeReadings:
    """Range readings of one sensor at N times."""

    range_m: F64          # (N,) what the sensor reports (inf: nothing within max range)
    true_range_m: F64     # (N,) exact distance to the terrain (inf: no hit within max range)
    outlier: NDArray[np.bool_]  # (N,) readings replaced by a random value
    origin_m: F64         # (N, 3) sensor origin in odom
    direction: F64        # (N, 3) unit beam direction in odom


@dataclass(frozen=True)
class RangeDraws:
    """The random numbers behind N readings of one range sensor, drawn in a fixed order."""

    noise: F64    # (N,) standard normal: the range noise in units of its sigma
    outlier: F64  # (N,) uniform [0, 1): a reading is an outlier where this < the fraction
    wrong: F64    # (N,) uniform within [min_range, max_range): the outlier's value

    def __getitem__(self, sel: slice) -> RangeDraws:
        return RangeDraws(self.noise[sel], self.outlier[sel], self.wrong[sel])


def range_draws(n: int, sensor: RangeSensorConfig, rng: np.random.Generator) -> RangeDraws:
    """Return the draws of `n` readings: normals, then uniforms, then outlier values."""
    noise = rng.normal(0.0, 1.0, n)
    outlier = rng.random(n)
    wrong = rng.uniform(sensor.min_range_m, sensor.max_range_m, n)
    return RangeDraws(noise, outlier, wrong)


GLARE_TERRAINS = ("outdoor",)
"""Terrains in daylight: their range readings carry clustered outliers (:class:`Glare`)."""
_GLARE_SEED = 20240611  # the sun's reflections are part of the course, not of the noise


@dataclass(frozen=True)
class Glare:
    """Clustered outliers: sun reflections along a few directions in the world.

    A reading whose beam points within `radius_rad` of one of the `directions` (unit vectors
    in odom, pointing down at the ground ahead, as the head's beams do) is an outlier with
    probability `probability` (on top of the independent ones): as the head sweeps through such a
    direction the wrong readings come in bursts, as daylight reflections do.
    """

    directions: F64     # (K, 3)
    radius_rad: float
    probability: float


def glare_for(terrain_name: str, sim: SimConfig) -> Glare | None:
    """Return the glare of a terrain (fixed directions per course), or None indoors / when off."""
    k = sim.glare_directions
    if terrain_name not in GLARE_TERRAINS or k <= 0 or sim.glare_probability <= 0.0:
        return None
    rng = np.random.default_rng(_GLARE_SEED)
    azimuth = rng.uniform(-0.8, 0.8, k)        # around the walking direction (+x)
    elevation = rng.uniform(-0.75, -0.35, k)   # down at the ground 0.3-0.8 m ahead
    d = np.column_stack([np.cos(elevation) * np.cos(azimuth),
                         np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return Glare(d, sim.glare_radius_rad, sim.glare_probability)


def range_readings(plan: WalkPlan, body: BodyState, pan_rad: F64, tilt_rad: F64,
                   sensor_name: str, sensor: RangeSensorConfig, outlier_fraction: float,
                   rng: np.random.Generator | RangeDraws, glare: Glare | None = None
                   ) -> RangeReadings:
    """Return the laser or IR readings for head angles at the body states.

    The beam is intersected exactly with the terrain. A reading has Gaussian noise of
    :func:`range_noise_sigma`; a hit beyond max range, or no hit, is reported as +inf
    (REP 117: no detection); a share `outlier_fraction` of the readings (daylight reflections,
    paper IV) is replaced by a value drawn uniformly within [min_range, max_range]. `rng` is a
    Generator, or the :func:`range_draws` of these readings (a streamed run draws the numbers of
    the whole run at once and takes them in slices, so it reads the same values as one call).
    With `glare`, a reading along a glare direction is an outlier with its probability too; it
    uses the same draws (no new ones), so the other readings do not change.
    """
    origin_b, laser_b, ir_b = head_beams(pan_rad, tilt_rad, plan.model.head)
    dir_b = laser_b if sensor_name == "laser" else ir_b
    origin = np.einsum("nij,nj->ni", body.rotation, origin_b) + body.position_m
    direction = np.einsum("nij,nj->ni", body.rotation, dir_b)
    true_r = plan.terrain.raycast(origin, direction, sensor.max_range_m)
    draws = rng if isinstance(rng, RangeDraws) else range_draws(true_r.shape[0], sensor, rng)
    finite = np.isfinite(true_r)
    measured = np.where(finite, true_r + draws.noise * range_noise_sigma(
        np.where(finite, true_r, 0.0), sensor), math.inf)
    measured = np.where(finite & (measured > sensor.max_range_m), math.inf, measured)
    measured = np.where(finite, np.maximum(measured, 0.0), measured)
    threshold = np.full(true_r.shape[0], outlier_fraction)
    if glare is not None:
        cos = direction @ glare.directions.T
        inside = np.any(cos >= math.cos(glare.radius_rad), axis=1)
        threshold = np.where(inside, outlier_fraction
                             + glare.probability * (1.0 - outlier_fraction), threshold)
    outlier = draws.outlier < threshold
    measured = np.where(outlier, draws.wrong, measured)
    return RangeReadings(measured, true_r, outlier, origin, direction)
