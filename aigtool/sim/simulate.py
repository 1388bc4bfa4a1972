"""The simulator's core: a seeded run from a terrain name and settings to records and truth.

:func:`simulate` is pure: the same arguments give the same :class:`Simulation`, down to the
bytes of the serial capture. The record stream is made in three steps:

1. the *canonical* stream of what the robot measures (joint encoders, foot forces, IMU at
   50 Hz; laser at 100 Hz and IR at 10 Hz, each reading preceded by a head JointState with the
   angles it was taken at), in the pipeline's order (time, then kind);
2. that stream encoded with the serial protocol (:func:`aigtool.ingest.serial.encode_records`)
   -- these bytes are the serial capture -- and decoded again, which quantises every value the
   way the wire does;
3. the decoded records, head-only JointStates included (in ROS logs they are /joint_states
   messages of the head controller, two joints each, at the time of every range reading), plus
   /tf_static mounts and, with `with_pose`, /tf odom -> base_link from the ground truth: what
   every ROS log format carries.

So all formats of one run hold identical values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES, Config
from aigtool.errors import AigtoolError
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    Range,
    Record,
    Transform,
    kind_order,
)
from aigtool.ingest.serial import HEAD_JOINT_NAMES, JOINT_NAMES, decode_bytes, encode_records
from aigtool.robot import FRAME_BASE, FRAME_HEAD_BASE, FRAME_IMU, FRAME_WORLD, RobotModel
from aigtool.robot.transforms import rpy_to_quat_xyzw
from aigtool.sim.gait import BodyState, GaitParams, WalkPlan, plan_walk
from aigtool.sim.sensors import (
    IR_FOV_RAD,
    LASER_FOV_RAD,
    calibration_error,
    foot_forces,
    glare_for,
    head_scan,
    imu_readings,
    joint_angles,
    quantize,
    range_readings,
)
from aigtool.sim.terrain import TERRAIN_NAMES, Terrain, make_terrain

F64 = NDArray[np.float64]

__all__ = ["DEFAULT_DURATION_S", "IR_PERIOD_NS", "JOINT_PERIOD_NS", "LASER_PERIOD_NS",
           "START_NS", "SimSettings", "Simulation", "Truth", "ideal_robot", "make_survey",
           "settings_from_config", "station_survey",
           "simulate"]

START_NS = 1_000_000_000
"""Robot clock at the first sample (1 s: a zero stamp means "unset" to some ROS tools)."""
JOINT_PERIOD_NS = 20_000_000   # joint encoders, foot forces, IMU: 50 Hz
LASER_PERIOD_NS = 10_000_000   # laser: 100 Hz
IR_PERIOD_NS = 100_000_000     # IR: 10 Hz
# The laser and IR clocks run offset from the 50 Hz tick so that no reading shares its time
# with an encoder frame (real sensors are not synchronised either).
LASER_OFFSET_NS = 3_000_000
IR_OFFSET_NS = 7_000_000

DEFAULT_DURATION_S: dict[str, float] = {"parcours": 120.0, "outdoor": 60.0, "flat": 60.0,
                                        "slope": 60.0, "stairs": 130.0, "blocks": 110.0}
"""Log length per terrain when --duration is not given."""

_SEED_STREAMS = ("forces", "imu", "laser", "ir", "survey", "calibration")
"""One Generator each; a new source is appended, so the others keep their draws."""


@dataclass(frozen=True)
class SimSettings:
    """Everything a run depends on besides the configuration's robot and sensor tables."""

    terrain: str
    duration_s: float
    seed: int = 0
    gait: str = "tripod"
    speed_mps: float = 0.06
    odometry_error_pct: float = 3.0
    outlier_fraction: float = 0.0
    with_pose: bool = False
    survey_noise_m: float = 0.002
    survey_spacing_m: float = 0.02
    survey_method: str = "stations"

    def as_dict(self) -> dict[str, Any]:
        """Return the settings as a JSON-able dict (for sim.json)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def ideal_robot(cfg: Config) -> Config:
    """Return `cfg` with the ideal robot of the shipped samples (``--ideal-robot``).

    1 N of foot-force noise per axis, exact link lengths and encoder zeros, no sensor latency
    and no clustered outliers: the robot before the realism of docs/simulator.md ("Realism").
    """
    return replace(cfg, sim=replace(cfg.sim, force_noise_n=1.0, link_error_m=0.0,
                                    joint_offset_rad=0.0, imu_latency_s=0.0,
                                    range_latency_s=0.0, glare_directions=0))


def settings_from_config(cfg: Config, terrain: str, **overrides: Any) -> SimSettings:
    """Return the settings of `terrain` with config.sim defaults, updated by non-None overrides.

    Raises
    ------
    AigtoolError
        Unknown terrain, or a value out of its range (the message names the option).
    """
    if terrain not in TERRAIN_NAMES:
        raise AigtoolError(f"simulate: unknown terrain {terrain!r}; expected one of "
                           f"{', '.join(TERRAIN_NAMES)}")
    s = cfg.sim
    base = SimSettings(terrain=terrain, duration_s=DEFAULT_DURATION_S[terrain], seed=0,
                       gait=s.gait, speed_mps=s.speed_mps,
                       odometry_error_pct=s.odometry_error_pct,
                       outlier_fraction=s.outlier_fraction, with_pose=False,
                       survey_noise_m=s.survey_noise_m, survey_spacing_m=s.survey_spacing_m)
    given = {k: v for k, v in overrides.items() if v is not None}
    out = replace(base, **given)
    check_settings(out, cfg)
    return out


def check_settings(st: SimSettings, cfg: Config) -> None:
    """Raise AigtoolError naming the first setting of `st` that is out of range."""
    def bad(what: str, value: object, expect: str) -> AigtoolError:
        return AigtoolError(f"simulate: {what} = {value!r} is invalid: expected {expect}")

    if not (math.isfinite(st.duration_s) and 0.0 < st.duration_s <= 86400.0):
        raise bad("--duration", st.duration_s, "seconds in (0, 86400]")
    if not 0.0 < st.speed_mps <= cfg.robot.max_speed_mps:
        raise bad("--walk-speed", st.speed_mps,
                  f"m/s in (0, {cfg.robot.max_speed_mps}] (robot.max_speed_mps)")
    if not 0.0 <= st.odometry_error_pct < 50.0:
        raise bad("--odometry-error", st.odometry_error_pct, "percent in [0, 50)")
    if st.survey_method not in SURVEY_METHODS:
        raise bad("--survey-method", st.survey_method, " or ".join(SURVEY_METHODS))
    if not 0.0 <= st.outlier_fraction <= 1.0:
        raise bad("--outliers", st.outlier_fraction, "a fraction in [0, 1]")
    if st.gait not in ("tripod", "wave"):
        raise bad("--gait", st.gait, "tripod or wave")
    if not 0.0 <= st.survey_noise_m <= 1.0:
        raise bad("--survey-noise", st.survey_noise_m, "metres in [0, 1]")
    if not 0.002 <= st.survey_spacing_m <= 1.0:
        raise bad("--survey-spacing", st.survey_spacing_m, "metres in [0.002, 1]")
    if not 0 <= st.seed < 2**63:
        raise bad("--seed", st.seed, "an integer in [0, 2^63)")


@dataclass(frozen=True)
class Truth:
    """Ground truth of a run (world frame odom)."""

    body_t_ns: NDArray[np.int64]  # (N,) at the 50 Hz ticks
    body_xyz_m: F64               # (N, 3) base_link origin
    body_rpy_rad: F64             # (N, 3) roll, pitch, yaw
    touchdown_t_ns: NDArray[np.int64]  # (M,) sorted by time, then leg order
    touchdown_leg: tuple[str, ...]     # (M,)
    touchdown_xyz_m: F64               # (M, 3) sole at touch-down (start: where it stands)
    walked_m: float                    # true distance walked along the path


@dataclass(frozen=True)
class Simulation:
    """The result of a run: the serial capture, the log records, the truth and the survey."""

    settings: SimSettings
    terrain: Terrain
    plan: WalkPlan
    serial_bytes: bytes
    log_records: list[Record]       # what the ROS logs carry, in order
    decoded_records: list[Record]   # all records decoded from the serial capture
    truth: Truth
    survey_xyz_m: F64               # (P, 3), rounded to 0.1 mm
    stats: dict[str, Any] = field(default_factory=dict)


def sample_ticks(duration_s: float, period_ns: int, offset_ns: int) -> NDArray[np.int64]:
    """Return the sample times (int64 ns) of a stream of `period_ns` from `offset_ns` on."""
    dur_ns = int(round(duration_s * 1e9))
    n = max((dur_ns - offset_ns + period_ns - 1) // period_ns, 0)
    return START_NS + offset_ns + np.arange(n, dtype=np.int64) * period_ns


def sim_seconds(t_ns: NDArray[np.int64]) -> F64:
    """Return `t_ns` as seconds since the start of the walk."""
    return (t_ns - START_NS).astype(np.float64) * 1e-9


def _readonly(a: F64) -> F64:
    a.flags.writeable = False
    return a


def static_transforms(model: RobotModel, cfg: Config) -> list[Record]:
    """Return the /tf_static records of the robot's fixed frames (head, sensors, feet)."""
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    out: list[Record] = []
    for child, xyz in ((FRAME_HEAD_BASE, model.head.mount_m), (FRAME_IMU, model.imu_mount_m)):
        out.append(Transform(START_NS, FRAME_BASE, child, _readonly(np.array(xyz, float)),
                             _readonly(ident.copy()), static=True, source=cfg.topics.tf_static))
    return out


def survey_points(terrain: Terrain, spacing_m: float, noise_m: float,
                  rng: np.random.Generator) -> F64:
    """Return the (N, 3) survey of `terrain`: a grid of `spacing_m` with Gaussian `noise_m`."""
    x0, x1, y0, y1 = terrain.survey_bounds_m
    nx = int(math.floor((x1 - x0) / spacing_m + 1e-9)) + 1
    ny = int(math.floor((y1 - y0) / spacing_m + 1e-9)) + 1
    # Positions and heights to 0.1 mm: far below the survey noise, and the PLY and the CSV
    # then hold the same values; heights are taken at the rounded positions.
    xs = np.round(x0 + np.arange(nx) * spacing_m, 4)
    ys = np.round(y0 + np.arange(ny) * spacing_m, 4)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    z = np.round(terrain.height(gx, gy) + rng.normal(0.0, noise_m, gx.shape), 4)
    return np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])


SURVEY_METHODS = ("stations", "grid")
"""How survey.ply is made: ray-cast from survey stations (default), or a grid of heights."""
SURVEY_STATIONS = 4
SURVEY_STATION_HEIGHT_M = 1.6
"""A terrestrial laser scanner on its tripod, this high above the ground under it."""


def station_survey(terrain: Terrain, spacing_m: float, noise_m: float,
                   rng: np.random.Generator) -> F64:
    """Return the (N, 3) survey of `terrain` as a laser scanner on a few stations measures it.

    :data:`SURVEY_STATIONS` stations stand along the middle of the survey area,
    :data:`SURVEY_STATION_HEIGHT_M` above the ground; each casts rays at a grid of aim points
    on z = 0 of spacing 2 x `spacing_m` (offset by half of that per station, so that the
    stations together aim at every point of a `spacing_m` grid) and records its first hit on
    the terrain, with Gaussian noise `noise_m` along the ray. What no station sees (behind a
    riser, a block or an obstacle) is missing: occlusion holes, as in a real survey; a surface
    seen at a grazing angle is sampled sparsely. The rays are exact (:meth:`Terrain.raycast`),
    not the terrain's height function.
    """
    x0, x1, y0, y1 = terrain.survey_bounds_m
    step = 2.0 * spacing_m
    out = []
    for k in range(SURVEY_STATIONS):
        sx = x0 + (k + 0.5) * (x1 - x0) / SURVEY_STATIONS
        sy = 0.5 * (y0 + y1)
        sz = float(terrain.height(np.array([sx]), np.array([sy]))[0]) + SURVEY_STATION_HEIGHT_M
        ox, oy = (k % 2) * spacing_m, (k // 2 % 2) * spacing_m
        xs = np.arange(x0 + ox, x1 + 1e-9, step)
        ys = np.arange(y0 + oy, y1 + 1e-9, step)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        aim = np.column_stack([gx.ravel() - sx, gy.ravel() - sy, np.full(gx.size, -sz)])
        dirs = aim / np.linalg.norm(aim, axis=1)[:, None]
        origin = np.repeat(np.array([[sx, sy, sz]]), dirs.shape[0], axis=0)
        r = terrain.raycast(origin, dirs, 30.0)
        r = r + rng.normal(0.0, noise_m, r.shape)
        hit = np.isfinite(r)
        pts = origin[hit] + r[hit, None] * dirs[hit]
        inside = ((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0)
                  & (pts[:, 1] <= y1))
        out.append(pts[inside])
    return np.round(np.concatenate(out), 4)


def make_survey(terrain: Terrain, settings: SimSettings, rng: np.random.Generator) -> F64:
    """Return the run's survey points by `settings.survey_method`."""
    if settings.survey_method == "grid":
        return survey_points(terrain, settings.survey_spacing_m, settings.survey_noise_m, rng)
    return station_survey(terrain, settings.survey_spacing_m, settings.survey_noise_m, rng)


RANGE_SENSORS: tuple[tuple[str, int, int, str, float], ...] = (
    ("laser", LASER_PERIOD_NS, LASER_OFFSET_NS, "laser", LASER_FOV_RAD),
    ("ir", IR_PERIOD_NS, IR_OFFSET_NS, "ir", IR_FOV_RAD),
)
"""Range sensors on the head: name, period, clock offset, config section, field of view."""


@dataclass(frozen=True)
class PreparedRun:
    """What a run fixes before its range readings: the walk, the seeded streams, the 50 Hz data.

    The 50 Hz arrays hold the head's default scan in `q20`'s last two columns.
    """

    plan: WalkPlan
    rngs: dict[str, np.random.Generator]
    t_j: NDArray[np.int64]   # (N,) joint, foot and IMU ticks
    body_j: BodyState        # the body at those ticks
    q20: F64                 # (N, 20) quantised encoder angles (JOINT_NAMES order)
    forces: F64              # (N, 6, 3)
    gyro: F64                # (N, 3)
    acc: F64                 # (N, 3)


def prepare_run(settings: SimSettings, cfg: Config) -> PreparedRun:
    """Return the walk and 50 Hz measurements of a run (shared by the batch and streamed runs)."""
    terrain = make_terrain(settings.terrain)
    model = RobotModel.from_config(cfg.robot)
    sim_cfg = cfg.sim
    params = GaitParams(gait=settings.gait, speed_mps=settings.speed_mps,
                        stride_m=sim_cfg.stride_m, swing_clearance_m=sim_cfg.swing_clearance_m,
                        odometry_error=settings.odometry_error_pct / 100.0,
                        body_tilt_gain=sim_cfg.body_tilt_gain, rest_s=sim_cfg.rest_s)
    plan = plan_walk(terrain, model, params, settings.duration_s)
    rngs = dict(zip(_SEED_STREAMS, (np.random.default_rng(s) for s in
                                    np.random.SeedSequence(settings.seed).spawn(
                                        len(_SEED_STREAMS))), strict=True))
    t_j = sample_ticks(settings.duration_s, JOINT_PERIOD_NS, 0)
    tau_j = sim_seconds(t_j)
    body_j = plan.body_state(tau_j)
    feet_w, stance = plan.feet(tau_j, body_j)
    calibration = calibration_error(model, sim_cfg, rngs["calibration"])
    legs_q = joint_angles(plan, tau_j, body_j, feet_w, calibration)
    pan_j, tilt_j = head_scan(tau_j, plan, sim_cfg)
    q20 = quantize(np.concatenate([legs_q.reshape(-1, 18), pan_j[:, None], tilt_j[:, None]],
                                  axis=1), sim_cfg.encoder_resolution_rad)
    forces = foot_forces(plan, tau_j, body_j, stance, sim_cfg, rngs["forces"])
    # the IMU's readings are stamped imu_latency_s after they were measured
    body_imu = (plan.body_state(tau_j - sim_cfg.imu_latency_s) if sim_cfg.imu_latency_s
                else body_j)
    gyro, acc = imu_readings(body_imu, sim_cfg, rngs["imu"])
    return PreparedRun(plan, rngs, t_j, body_j, q20, forces, gyro, acc)


def simulate(settings: SimSettings, cfg: Config) -> Simulation:
    """Return the simulated run of `settings` with the robot and sensors of `cfg`.

    Raises
    ------
    AigtoolError
        Invalid settings, or a robot geometry that cannot walk the terrain.
    """
    check_settings(settings, cfg)
    run = prepare_run(settings, cfg)
    plan, rngs, sim_cfg, res = run.plan, run.rngs, cfg.sim, cfg.sim.encoder_resolution_rad
    model, terrain = plan.model, plan.terrain
    t_j, body_j, q20 = run.t_j, run.body_j, run.q20
    forces, gyro, acc = run.forces, run.gyro, run.acc

    # ---- range sensors on the head
    ranges: list[tuple[NDArray[np.int64], str, F64, F64, F64, float]] = []
    for name, period, offset, sensor, fov in RANGE_SENSORS:
        sensor_cfg = getattr(cfg.sensors, sensor)
        t_r = sample_ticks(settings.duration_s, period, offset)
        tau_r = sim_seconds(t_r)
        # measured range_latency_s before its stamp, with the head where it was then; the
        # reading carries the head angles of its stamp
        tau_m = tau_r - sim_cfg.range_latency_s
        body_r = plan.body_state(tau_m)
        pan_m, tilt_m = head_scan(tau_m, plan, sim_cfg)
        readings = range_readings(plan, body_r, pan_m, tilt_m, name, sensor_cfg,
                                  settings.outlier_fraction, rngs[name],
                                  glare_for(terrain.name, sim_cfg))
        pan, tilt = head_scan(tau_r, plan, sim_cfg)
        ranges.append((t_r, name, quantize(pan, res), quantize(tilt, res), readings.range_m,
                       fov))

    canonical = canonical_stream(t_j, q20, forces, gyro, acc, ranges, cfg)
    serial_bytes = encode_records(canonical)
    decoded, dstats = decode_bytes(serial_bytes, f"simulated {settings.terrain}")
    if (dstats.bytes_skipped or dstats.crc_failures or dstats.length_errors
            or len(decoded) != len(canonical)):
        raise AigtoolError(f"simulate: the serial round trip lost data ({dstats}); the serial "
                           "codec and the simulator disagree")
    # The head-only JointStates stay: on a ROS robot the head controller publishes its own
    # /joint_states messages, and they give every range reading the head angles it was taken at,
    # exactly as the serial laser and IR frames do.
    log_records = list(decoded)
    extra = static_transforms(model, cfg)
    quat = rpy_to_quat_xyzw(body_j.rpy_rad)
    if settings.with_pose:
        for k in range(t_j.shape[0]):
            extra.append(Transform(int(t_j[k]), FRAME_WORLD, FRAME_BASE,
                                   _readonly(body_j.position_m[k].copy()),
                                   _readonly(quat[k].copy()), static=False,
                                   source=cfg.topics.tf))
    log_records = merge_records(extra, log_records)

    truth = _truth(plan, t_j, body_j)
    survey = make_survey(terrain, settings, rngs["survey"])
    n_laser = ranges[0][0].shape[0]
    stats = {
        "walked_m": round(truth.walked_m, 6),
        "records": len(log_records),
        "serial_frames": dstats.frames_decoded,
        "joint_states": int(t_j.shape[0]),
        "laser_readings": n_laser,
        "laser_no_hit": int(np.sum(~np.isfinite(ranges[0][4]))),
        "ir_readings": int(ranges[1][0].shape[0]),
        "touchdowns": int(truth.touchdown_t_ns.shape[0]),
        "survey_points": int(survey.shape[0]),
    }
    return Simulation(settings=settings, terrain=terrain, plan=plan, serial_bytes=serial_bytes,
                      log_records=log_records, decoded_records=decoded, truth=truth,
                      survey_xyz_m=survey, stats=stats)


def canonical_stream(t_j: NDArray[np.int64], q20: F64, forces: F64, gyro: F64, acc: F64,
                      ranges: list[tuple[NDArray[np.int64], str, F64, F64, F64, float]],
                      cfg: Config) -> list[Record]:
    """Return the measured records in pipeline order (time, then kind; see records.sort_key)."""
    q20 = _readonly(q20)
    forces = _readonly(forces)
    gyro = _readonly(gyro)
    acc = _readonly(acc)
    recs: list[Record] = []
    times: list[int] = []
    for k, t in enumerate(t_j.tolist()):
        recs.append(JointState(t, JOINT_NAMES, q20[k], "encoders"))
        recs.append(Imu(t, FRAME_IMU, None, gyro[k], acc[k], "imu"))
        for i, leg in enumerate(LEG_NAMES):
            recs.append(FootForce(t, leg, forces[k, i], "feet"))
        times.extend([t] * (2 + len(LEG_NAMES)))
    for t_r, name, pan, tilt, rng_m, fov in ranges:
        sensor = cfg.sensors.laser if name == "laser" else cfg.sensors.ir
        frame = f"{name}_link"
        heads = _readonly(np.column_stack([pan, tilt]))
        for k, t in enumerate(t_r.tolist()):
            recs.append(JointState(t, HEAD_JOINT_NAMES, heads[k], name))
            recs.append(Range(t, name, frame, float(rng_m[k]), sensor.min_range_m,
                              sensor.max_range_m, fov, name))
            times.extend([t, t])
    # Stable sort by time: within one time the order of creation already is the kind order
    # (JointState, Imu, FootForce; a head JointState before its Range).
    order = np.argsort(np.asarray(times, dtype=np.int64), kind="stable")
    return [recs[i] for i in order.tolist()]


def merge_records(first: list[Record], second: list[Record]) -> list[Record]:
    """Return both record lists merged by (time, kind), `first` winning ties of equal kind."""
    allr = first + second
    t = np.fromiter((r.t_ns for r in allr), dtype=np.int64, count=len(allr))
    kind = np.fromiter((kind_order(r) for r in allr), dtype=np.int64, count=len(allr))
    order = np.lexsort((np.arange(len(allr)), kind, t))
    return [allr[i] for i in order.tolist()]


def _truth(plan: WalkPlan, t_j: NDArray[np.int64], body: BodyState) -> Truth:
    tds: list[tuple[int, int, F64]] = []
    for i in range(len(LEG_NAMES)):
        times = plan.td_time_s[i]
        for k in range(times.shape[0]):
            tau = 0.0 if k == 0 else float(times[k])
            t_ns = START_NS + int(round(tau * 1e9))
            tds.append((t_ns, i, plan.td_xyz_m[i][k]))
    tds.sort(key=lambda x: (x[0], x[1]))
    return Truth(
        body_t_ns=t_j, body_xyz_m=body.position_m, body_rpy_rad=body.rpy_rad,
        touchdown_t_ns=np.array([x[0] for x in tds], dtype=np.int64),
        touchdown_leg=tuple(LEG_NAMES[x[1]] for x in tds),
        touchdown_xyz_m=np.array([x[2] for x in tds]).reshape(-1, 3),
        walked_m=plan.profile.distance_m)
