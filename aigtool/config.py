"""Every parameter of aigtool as a typed dataclass; TOML loading and commented TOML output.

Defaults are the paper's values where it gives them (LAURON III, section II and III) and the
decisions in docs/ (pipeline.md, grid.md, fuzzy-rules.md, robot.md) where it does not. A config
file may set any subset of the keys; an unknown key or an out-of-range value is a
:class:`ConfigError` naming the key and the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

from aigtool.errors import ConfigError
from aigtool.sensors import SENSORS, config_value

LEG_NAMES: tuple[str, ...] = ("LF", "LM", "LR", "RF", "RM", "RR")


def _f(default: Any, doc: str, lo: float | None = None, hi: float | None = None,
       choices: tuple[str, ...] | None = None) -> Any:
    meta = {"doc": doc, "min": lo, "max": hi, "choices": choices}
    if isinstance(default, (dict, list)):
        return field(default_factory=lambda: json.loads(json.dumps(default)), metadata=meta)
    return field(default=default, metadata=meta)


def _sub(factory: Any, doc: str) -> Any:
    return field(default_factory=factory, metadata={"doc": doc})


@dataclass
class GridConfig:
    """The 3D base map (paper III-B) and the 2D global map."""

    resolution_xy_m: float = _f(0.05, "cell size in x and y (paper: 5 x 5 cm)", 0.005, 1.0)
    resolution_z_m: float = _f(0.01, "cell size in height (paper: 1 cm)", 0.001, 1.0)
    size_xy_m: float = _f(8.0, "side of the square base map around the robot (paper: about 4 m "
                              "in each direction)", 0.5, 100.0)
    height_span_m: float = _f(2.0, "height of the base map window", 0.05, 20.0)
    height_below_m: float = _f(1.2, "how far the window reaches below the body origin",
                               0.0, 20.0)
    z_scroll_step_m: float = _f(0.25, "the height window follows the body in steps of this size",
                                0.01, 10.0)
    occ_min: float = _f(0.6, "minimum occupancy of a cell to count as surface (Alg. 1)", 0.5, 1.0)
    cred_min: float = _f(0.25, "a cell with a lower credibility is unclassified", 0.0, 1.0)
    global_tile_cells: int = _f(64, "side of a global-map tile, in cells", 8, 4096)


@dataclass
class RangeSensorConfig:
    """A distance sensor: valid range and the expert-knowledge quality the fuzzy rules see."""

    quality: float = _f(0.8, "sensor quality fed to the fuzzy rules (expert knowledge)", 0.0, 1.0)
    min_range_m: float = _f(0.2, "readings below this are dropped and counted", 0.0, 1000.0)
    max_range_m: float = _f(5.0, "readings above this are dropped and counted", 0.0, 1000.0)
    noise_min_m: float = _f(0.005, "standard deviation of the reading at min range", 0.0, 1.0)
    noise_max_m: float = _f(0.03, "standard deviation of the reading at max range", 0.0, 1.0)


def _laser() -> RangeSensorConfig:
    return RangeSensorConfig()


def _ir() -> RangeSensorConfig:
    return RangeSensorConfig(quality=0.5, min_range_m=0.1, max_range_m=0.8,
                             noise_min_m=0.005, noise_max_m=0.02)


@dataclass
class ScannerConfig(RangeSensorConfig):
    """A scanning sensor: the range sensor's keys, and the echo a multi-echo scan gives."""

    quality: float = _f(0.7, "sensor quality fed to the fuzzy rules (expert knowledge)", 0.0, 1.0)
    min_range_m: float = _f(0.1, "readings below this (or below the message's range_min) are "
                                 "dropped and counted", 0.0, 1000.0)
    max_range_m: float = _f(30.0, "readings above this (or above the message's range_max) are "
                                  "dropped and counted", 0.0, 1000.0)
    noise_min_m: float = _f(0.01, "standard deviation of the reading at min range", 0.0, 1.0)
    noise_max_m: float = _f(0.03, "standard deviation of the reading at max range", 0.0, 1.0)
    echo: str = _f("first", "the echo of a sensor_msgs/MultiEchoLaserScan beam taken: the first "
                            "(nearest surface) or the last (through dust, rain, foliage)",
                   choices=("first", "last"))


@dataclass
class FootSensorConfig:
    """The three-axis foot force sensors on the lower legs."""

    quality: float = _f(0.95, "sensor quality of a foot contact fed to the fuzzy rules", 0.0, 1.0)
    contact_force_n: float = _f(20.0, "a swinging foot touches down when |F| exceeds this for "
                                      "debounce_samples readings in a row (docs/robot.md, "
                                      "Foot contact)", 0.0, 10000.0)
    release_force_n: float = _f(12.0, "a standing foot lifts off at the first reading with |F| at "
                                      "or below this (hysteresis: at most contact_force_n)",
                                0.0, 10000.0)
    debounce_samples: int = _f(2, "readings in a row above contact_force_n before a touch-down "
                                  "(1: at once)", 1, 100)
    foot_height_m: float = _f(0.03, "height of the foot above its sole: these cells are free "
                                    "while it stands", 0.0, 0.5)


@dataclass
class SensorsConfig:
    laser: RangeSensorConfig = _sub(_laser, "the laser distance sensor in the head (paper: "
                                            "20-500 cm, resolution 0.5-3 cm)")
    ir: RangeSensorConfig = _sub(_ir, "the infrared distance sensor in the head")
    scanner: ScannerConfig = _sub(ScannerConfig, "LaserScan, MultiEchoLaserScan and PointCloud2 "
                                                 "sensors (2D and 3D lidars, depth cameras)")
    foot: FootSensorConfig = _sub(FootSensorConfig, "foot force sensors")


@dataclass
class LegConfig:
    """One leg: where its coxa joint sits on the body and which way it points.

    Joint conventions (docs/robot.md): the coxa turns about the body z axis, positive counter-
    clockwise seen from above, 0 = the leg points along `mount_yaw_rad`; the femur angle is the
    elevation of the femur above the horizontal, positive lifts the knee; the tibia angle is the
    knee flexion from the straight-leg line, positive bends the foot down.
    """

    mount_x_m: float = _f(0.0, "x of the coxa joint in base_link", -5.0, 5.0)
    mount_y_m: float = _f(0.0, "y of the coxa joint in base_link", -5.0, 5.0)
    mount_z_m: float = _f(0.0, "z of the coxa joint in base_link", -5.0, 5.0)
    mount_yaw_rad: float = _f(0.0, "direction the leg points at zero coxa angle", -math.pi,
                              math.pi)


# Coxa joints along a narrow stick-insect body (front/middle/rear x, half width y). The default
# mount yaw points each leg at its nominal foothold, so the nominal coxa angle is zero.
_MOUNT_X_M = {"F": 0.18, "M": 0.0, "R": -0.18}
_MOUNT_Y_M = 0.07
_STANCE_X_M = 0.35
_STANCE_Y_M = 0.35


def _legs() -> dict[str, LegConfig]:
    out: dict[str, LegConfig] = {}
    for leg in LEG_NAMES:
        side = 1.0 if leg[0] == "L" else -1.0
        mx = _MOUNT_X_M[leg[1]]
        foot_x = {"F": _STANCE_X_M, "M": 0.0, "R": -_STANCE_X_M}[leg[1]]
        yaw = math.atan2(side * (_STANCE_Y_M - _MOUNT_Y_M), foot_x - mx)
        out[leg] = LegConfig(mount_x_m=mx, mount_y_m=side * _MOUNT_Y_M, mount_z_m=0.0,
                             mount_yaw_rad=round(yaw, 6))
    return out


@dataclass
class HeadConfig:
    """The pan-tilt head carrying the laser and the IR sensor.

    Pan turns about the body z axis (positive left), tilt is the beam's elevation (negative
    looks down). The laser beam leaves the sensor origin along the tilted x axis; the IR beam
    leaves the same origin, pitched further by `ir_tilt_offset_rad`.
    """

    mount_x_m: float = _f(0.30, "x of the pan axis in base_link", -5.0, 5.0)
    mount_y_m: float = _f(0.0, "y of the pan axis in base_link", -5.0, 5.0)
    mount_z_m: float = _f(0.06, "z of the pan axis in base_link", -5.0, 5.0)
    tilt_offset_m: float = _f(0.03, "distance from the pan axis to the tilt axis, along the "
                                    "panned x axis", 0.0, 1.0)
    sensor_offset_m: float = _f(0.02, "distance from the tilt axis to the sensors' origin",
                                0.0, 1.0)
    pan_limit_rad: float = _f(1.57, "the pan joint moves within +-this", 0.0, math.pi)
    tilt_min_rad: float = _f(-1.2, "lowest tilt (negative looks down)", -math.pi, math.pi)
    tilt_max_rad: float = _f(0.5, "highest tilt", -math.pi, math.pi)
    ir_tilt_offset_rad: float = _f(-0.5, "elevation of the IR beam relative to the laser beam "
                                         "(negative: the IR looks further down, short range)",
                                   -math.pi / 2, math.pi / 2)


@dataclass
class RobotConfig:
    """LAURON III: a stick-insect-like hexapod, six legs of three joints, a pan-tilt head."""

    coxa_m: float = _f(0.07, "length of the first leg segment (coxa)", 0.0, 2.0)
    femur_m: float = _f(0.20, "length of the second leg segment (femur)", 0.0, 2.0)
    tibia_m: float = _f(0.28, "length of the lower leg (tibia), to the sole", 0.0, 2.0)
    coxa_limit_rad: float = _f(1.2, "the coxa joint moves within +-this of its mount yaw",
                               0.0, math.pi)
    femur_min_rad: float = _f(-1.2, "lowest femur elevation", -math.pi, math.pi)
    femur_max_rad: float = _f(1.6, "highest femur elevation", -math.pi, math.pi)
    tibia_min_rad: float = _f(0.0, "smallest knee flexion (0 = leg straight)", -math.pi,
                              math.pi)
    tibia_max_rad: float = _f(2.7, "largest knee flexion", -math.pi, math.pi)
    body_height_m: float = _f(0.18, "nominal height of base_link above the ground while walking "
                                    "(paper: at most 0.36 m)", 0.0, 0.36)
    max_speed_mps: float = _f(0.3, "maximum walking speed (paper: 0.3 m/s); the fuzzy motion "
                                   "status is speed / this", 0.01, 10.0)
    mass_kg: float = _f(18.0, "mass of the robot with all components (paper: about 18 kg)",
                        0.1, 1000.0)
    stance_x_m: float = _f(_STANCE_X_M, "nominal foot x of the front and rear legs from the body "
                                        "centre (paper: about 70 cm lengthwise between "
                                        "footsteps)", 0.0, 2.0)
    stance_y_m: float = _f(_STANCE_Y_M, "nominal foot y from the body centre line (paper: about "
                                        "70 cm across between footsteps)", 0.0, 2.0)
    imu_x_m: float = _f(-0.05, "x of the inertial box (imu_link, axes as base_link)", -5.0, 5.0)
    imu_y_m: float = _f(0.0, "y of the inertial box in base_link", -5.0, 5.0)
    imu_z_m: float = _f(0.04, "z of the inertial box in base_link", -5.0, 5.0)
    legs: dict[str, LegConfig] = _sub(_legs, "leg mounts, one table per leg (LF LM LR RF RM RR)")
    head: HeadConfig = _sub(HeadConfig, "the pan-tilt sensor head")


@dataclass
class SimConfig:
    """Defaults of `aigtool simulate` (the command's options override them)."""

    speed_mps: float = _f(0.06, "true walking speed of the body (LAURON walks 0.05-0.1 m/s)",
                          0.001, 10.0)
    gait: str = _f("tripod", "leg coordination", choices=("tripod", "wave"))
    stride_m: float = _f(0.12, "commanded body travel per gait cycle (what leg odometry sees); "
                               "also the step length of a foot", 0.02, 0.5)
    swing_clearance_m: float = _f(0.05, "a swinging foot passes this high above the highest "
                                        "terrain between lift-off and touch-down", 0.0, 0.5)
    odometry_error_pct: float = _f(3.0, "legs slip: the body moves (100 - this) % of the stance "
                                        "stroke the encoders show", 0.0, 50.0)
    outlier_fraction: float = _f(0.0, "share of laser and IR readings that are wrong (uniform "
                                      "within range; daylight outdoors)", 0.0, 1.0)
    glare_directions: int = _f(3, "outdoor: sun reflections along this many directions give "
                                  "clustered outliers (0: none; docs/simulator.md, Realism)",
                               0, 20)
    glare_radius_rad: float = _f(0.1, "outdoor: a beam within this angle of a glare direction "
                                      "may be an outlier", 0.0, 1.0)
    glare_probability: float = _f(0.7, "outdoor: the share of readings along a glare direction "
                                       "that are outliers", 0.0, 1.0)
    scan_distance_m: float = _f(0.40, "the laser scans a line this far in front of the head "
                                      "(paper IV: about 40 cm)", 0.05, 5.0)
    scan_half_width_m: float = _f(0.35, "half length of the scanned line, left and right",
                                  0.0, 5.0)
    scan_period_s: float = _f(1.5, "time of one left-right-left sweep of the head", 0.1, 60.0)
    encoder_resolution_rad: float = _f(0.0005, "joint encoder quantisation step", 1e-6, 0.1)
    force_noise_n: float = _f(4.0, "standard deviation of each foot force axis (a real foot "
                                   "sensor: 3-5 N)", 0.0, 100.0)
    link_error_m: float = _f(0.001, "kinematic calibration error: standard deviation of each "
                                    "leg link's true length from robot.coxa_m/femur_m/tibia_m",
                             0.0, 0.05)
    joint_offset_rad: float = _f(0.002, "kinematic calibration error: standard deviation of each "
                                        "leg encoder's zero", 0.0, 0.2)
    imu_latency_s: float = _f(0.004, "the IMU's readings are stamped this long after they were "
                                     "measured", 0.0, 0.1)
    range_latency_s: float = _f(0.005, "the laser's and IR's readings are stamped this long "
                                       "after they were measured (the head has moved on)",
                                0.0, 0.1)
    gyro_noise_rps: float = _f(0.002, "standard deviation of each gyro axis", 0.0, 10.0)
    gyro_bias_rps: float = _f(0.005, "standard deviation of each gyro axis' constant bias",
                              0.0, 10.0)
    accel_noise_mps2: float = _f(0.03, "standard deviation of each accelerometer axis",
                                 0.0, 100.0)
    accel_bias_mps2: float = _f(0.05, "standard deviation of each accelerometer axis' "
                                      "constant bias", 0.0, 100.0)
    body_tilt_gain: float = _f(0.5, "the body pitches and rolls this share of the ground "
                                    "inclination under its feet", 0.0, 1.0)
    rest_s: float = _f(1.0, "the robot stands still this long at the start and the end",
                       0.0, 60.0)
    survey_spacing_m: float = _f(0.02, "point spacing of survey.ply / survey.csv", 0.002, 1.0)
    survey_noise_m: float = _f(0.002, "standard deviation of the survey's heights", 0.0, 1.0)


@dataclass
class FootholdConfig:
    """Foot environment maps and the foothold choice (paper III-C, Alg. 2)."""

    map_size_m: float = _f(0.35, "side of the square foot environment map L (paper: 25-50 cm)",
                           0.05, 5.0)
    cell_m: float = _f(0.05, "cell size of the foot map (paper: 5 x 5 cm)", 0.005, 1.0)
    cred_min: float = _f(0.25, "cred(L) at or below this requests a scan (eq. 4)", 0.0, 1.0)
    reach_up_m: float = _f(0.15, "a foot can step this far above its current height", 0.0, 2.0)
    reach_down_m: float = _f(0.20, "a foot can step this far below its current height", 0.0, 2.0)
    k_l: str = _f("edge", "distance weighting of eq. 5: 'paper' uses eq. 6 as published; 'edge' "
                  "(default) also keeps off step edges (docs/footholds.md)",
                  choices=("paper", "edge"))
    workspace_m: float = _f(0.10, "radius of the leg's workspace: with k_l = 'edge' the foothold "
                            "is chosen within it (docs/footholds.md)", 0.0, 1.0)
    workspace_ahead: float = _f(0.75, "workspace centre: the leg's nominal foot at lift-off plus "
                                "this share of the step (0.75: a tripod touch-down)", 0.0, 2.0)


@dataclass
class TopicsConfig:
    """Topic names in ROS logs; {leg} stands for LF, LM, ..."""

    joint_states: str = _f("/joint_states", "sensor_msgs/JointState: 18 leg joints and head")
    laser: str = _f("/laser/range", "sensor_msgs/Range of the head laser")
    ir: str = _f("/ir/range", "sensor_msgs/Range of the head IR sensor")
    foot_wrench: str = _f("/foot/{leg}/wrench", "geometry_msgs/WrenchStamped, one topic per foot")
    imu: str = _f("/imu/data", "sensor_msgs/Imu of the inertial box")
    tf: str = _f("/tf", "tf2_msgs/TFMessage")
    tf_static: str = _f("/tf_static", "tf2_msgs/TFMessage, latched mounts")
    odometry: str = _f("/odom", "nav_msgs/Odometry")
    pose: str = _f("/pose", "geometry_msgs/PoseStamped or PoseWithCovarianceStamped: the body's "
                            "pose in the message's frame (other topics of these types are "
                            "ignored)")
    scan: str = _f("/scan", "sensor_msgs/LaserScan (other robots)")
    points: str = _f("/points", "sensor_msgs/PointCloud2 (other robots)")


@dataclass
class PoseConfig:
    """Where the body pose comes from."""

    source: str = _f("auto", "auto: TF joining world and body, then odometry, then leg odometry "
                             "with the IMU (docs/frames.md)",
                     choices=("auto", "tf", "odometry", "legs"))
    world_frame: str = _f("odom", "world frame, z up (a leading slash and tf_prefix are "
                                  "ignored)")
    body_frame: str = _f("base_link", "body frame, x forward; the world frame itself for a "
                                      "sensor on a fixed base")
    tf_prefix: str = _f("", "removed from the front of every frame name, the log's and these "
                            "(ROS 1 tf_prefix: 'robot1' turns '/robot1/laser' into 'laser')")
    max_tf_gap_s: float = _f(0.5, "a reading between two samples of a moving TF edge further "
                                  "apart than this is dropped (counted as tf_gap)", 0.0, 3600.0)
    max_tf_extrapolation_s: float = _f(0.1, "a reading this much before the first or after the "
                                            "last sample of a moving TF edge takes that sample; "
                                            "further it is dropped (tf_extrapolation)",
                                       0.0, 3600.0)
    calibrate_at_rest: bool = _f(True, "leg odometry: while the robot stands still on all feet "
                                       "at the start of the log, take the ground as level and "
                                       "calibrate the IMU's gyro and accelerometer biases "
                                       "(docs/robot.md)")
    rest_tilt_max_rad: float = _f(0.02, "at rest, the largest angle between the accelerometer's "
                                        "gravity and the feet's level-ground attitude taken "
                                        "for accelerometer bias (0.2 m/s^2); beyond it the "
                                        "ground is taken as sloping and only the gyro is "
                                        "calibrated", 0.0, 0.5)


@dataclass
class DiffConfig:
    """Tolerances of `aigtool diff` (golden-map comparison in CI, docs/ci.md)."""

    tol_height_m: float = _f(0.001, "cells whose heights differ by more than this differ "
                                    "(a tenth of the 1 cm height cell)", 0.0, 100.0)
    tol_cred: float = _f(0.001, "cells whose credibility or occupancy differ by more than this "
                                "differ", 0.0, 1.0)


@dataclass
class Config:
    """The complete configuration."""

    rules: str = _f("", "fuzzy rules file; empty means the rules shipped with aigtool")
    grid: GridConfig = _sub(GridConfig, "the advanced inference grid")
    sensors: SensorsConfig = _sub(SensorsConfig, "sensor models")
    robot: RobotConfig = _sub(RobotConfig, "robot geometry (LAURON III defaults)")
    footholds: FootholdConfig = _sub(FootholdConfig, "foothold selection")
    topics: TopicsConfig = _sub(TopicsConfig, "topic names in ROS logs")
    pose: PoseConfig = _sub(PoseConfig, "pose estimation")
    diff: DiffConfig = _sub(DiffConfig, "map comparison (aigtool diff)")
    sim: SimConfig = _sub(SimConfig, "the simulator (`aigtool simulate`)")

    def sha256(self) -> str:
        """Return the hex SHA-256 of the canonical JSON form of this configuration."""
        blob = json.dumps(dataclasses.asdict(self), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()


# ---------------------------------------------------------------- loading

def _check_scalar(value: Any, typ: Any, meta: dict[str, Any], key: str, where: str) -> Any:
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: key '{key}' must be true or false, got {value!r}")
        return value
    if typ in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: key '{key}' must be a number, got {value!r}")
        if typ is int and not isinstance(value, int):
            raise ConfigError(f"{where}: key '{key}' must be a whole number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: key '{key}' must be finite, got {value!r}")
        lo, hi = meta.get("min"), meta.get("max")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ConfigError(f"{where}: key '{key}' = {value!r} is out of range [{lo}, {hi}]")
        return typ(value)
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: key '{key}' must be a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{where}: key '{key}' = {value!r} is not one of "
                              f"{', '.join(choices)}")
        return value
    raise ConfigError(f"{where}: key '{key}' has an unsupported type")  # pragma: no cover


def _apply(obj: Any, data: dict[str, Any], prefix: str, where: str) -> None:
    hints = get_type_hints(type(obj))
    fields = {f.name: f for f in dataclasses.fields(obj)}
    for key, value in data.items():
        full = f"{prefix}{key}"
        if key not in fields:
            raise ConfigError(f"{where}: unknown key '{full}'")
        typ = hints[key]
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: key '{full}' must be a table")
            _apply(current, value, f"{full}.", where)
        elif get_origin(typ) is dict:
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: key '{full}' must be a table")
            item_type = get_args(typ)[1]
            for name, sub in value.items():
                if name not in current:
                    raise ConfigError(f"{where}: unknown key '{full}.{name}' "
                                      f"(expected one of {', '.join(current)})")
                if not isinstance(sub, dict):
                    raise ConfigError(f"{where}: key '{full}.{name}' must be a table")
                assert dataclasses.is_dataclass(item_type)
                _apply(current[name], sub, f"{full}.{name}.", where)
        else:
            setattr(obj, key, _check_scalar(value, typ, dict(fields[key].metadata), full, where))


def _validate(cfg: Config, where: str) -> None:
    for kind in SENSORS:
        section = kind.quality_key.rpartition(".")[0]  # the kind's table: sensors.<name>
        s = config_value(cfg, section)
        if isinstance(s, RangeSensorConfig) and s.min_range_m >= s.max_range_m:
            raise ConfigError(f"{where}: key '{section}.min_range_m' = {s.min_range_m} must "
                              f"be below max_range_m = {s.max_range_m}")
    g = cfg.grid
    if g.height_below_m > g.height_span_m:
        raise ConfigError(f"{where}: key 'grid.height_below_m' = {g.height_below_m} exceeds "
                          f"grid.height_span_m = {g.height_span_m}")
    if g.size_xy_m < 2 * g.resolution_xy_m:
        raise ConfigError(f"{where}: key 'grid.size_xy_m' must hold at least two cells")
    if cfg.footholds.map_size_m < cfg.footholds.cell_m:
        raise ConfigError(f"{where}: key 'footholds.map_size_m' is smaller than one cell")
    h = cfg.robot.head
    if h.tilt_min_rad >= h.tilt_max_rad:
        raise ConfigError(f"{where}: key 'robot.head.tilt_min_rad' must be below tilt_max_rad")


def load_config(path: str | Path | None = None) -> Config:
    """Return the default configuration updated with the TOML file at `path` (if given)."""
    cfg = Config()
    if path is None:
        return cfg
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text at byte {exc.start}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    _apply(cfg, data, "", str(p))
    _validate(cfg, str(p))
    return cfg


# ---------------------------------------------------------------- commented TOML output

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    raise TypeError(value)  # pragma: no cover


def _range_note(meta: dict[str, Any]) -> str:
    if meta.get("choices"):
        return f" (one of: {', '.join(meta['choices'])})"
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None or hi is not None:
        return f" [{lo} .. {hi}]"
    return ""


def _emit(obj: Any, table: str, doc: str, out: list[str]) -> None:
    scalars, tables = [], []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) or isinstance(value, dict):
            tables.append((f, value))
        else:
            scalars.append((f, value))
    if table and (scalars or not tables):
        out.append("")
        if doc:
            out.append(f"# {doc}")
        out.append(f"[{table}]")
    for f, value in scalars:
        out.append(f"# {f.metadata.get('doc', '')}{_range_note(dict(f.metadata))}")
        out.append(f"{f.name} = {_toml_value(value)}")
    for f, value in tables:
        name = f"{table}.{f.name}" if table else f.name
        if isinstance(value, dict):
            for key, sub in value.items():
                _emit(sub, f"{name}.{key}", f"{f.metadata.get('doc', '')}: {key}", out)
        else:
            _emit(value, name, f.metadata.get("doc", ""), out)


def dump_toml(cfg: Config) -> str:
    """Return `cfg` as commented TOML that :func:`load_config` reads back to an equal Config."""
    out = ["# aigtool configuration. Every key is optional; these are the defaults.",
           "# Units: metres, radians, newtons, seconds unless a key says otherwise."]
    _emit(cfg, "", "", out)
    return "\n".join(out) + "\n"
