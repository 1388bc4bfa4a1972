"""Format-neutral records: what every reader yields and every log writer takes.

All times are int64 nanoseconds of the robot clock (ROS header stamp, or the serial frame's robot
timestamp). Angles in radians, lengths in metres, forces in newtons. `source` is the topic name or
serial frame type the record came from. Arrays are float64 and read-only by convention.

Records are plain slotted dataclasses, not frozen ones: a 10-minute log holds ~600k of them and
a frozen dataclass's ``__init__`` costs about twice as much (it sets every field through
``object.__setattr__``). Treat them as immutable all the same.

A reader yields records in log order; :func:`sort_key` gives the order the pipeline applies them in
(time, then sensor kind, then arrival), per docs/pipeline.md.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(slots=True)
class JointState:
    """Joint positions by name (sensor_msgs/JointState; serial encoder frame)."""

    t_ns: int
    names: tuple[str, ...]
    position_rad: F64
    source: str = ""


@dataclass(slots=True)
class FootForce:
    """Three-axis force at one foot, in the foot sensor frame (geometry_msgs/WrenchStamped)."""

    t_ns: int
    leg: str
    force_n: F64  # shape (3,)
    source: str = ""


@dataclass(slots=True)
class Range:
    """One distance reading of a point sensor (sensor_msgs/Range): 'laser' or 'ir'."""

    t_ns: int
    sensor: str
    frame_id: str
    range_m: float
    min_range_m: float
    max_range_m: float
    field_of_view_rad: float = 0.0
    source: str = ""


@dataclass(slots=True)
class Imu:
    """Inertial box reading (sensor_msgs/Imu). orientation_xyzw is None when not estimated."""

    t_ns: int
    frame_id: str
    orientation_xyzw: F64 | None
    angular_velocity_rps: F64  # shape (3,)
    linear_acceleration_mps2: F64  # shape (3,)
    source: str = ""


@dataclass(slots=True)
class Transform:
    """A rigid transform parent <- child (one entry of tf2_msgs/TFMessage)."""

    t_ns: int
    parent: str
    child: str
    translation_m: F64  # shape (3,)
    rotation_xyzw: F64  # shape (4,)
    static: bool = False
    source: str = ""


@dataclass(slots=True)
class Odometry:
    """Pose of `child` in `parent` (nav_msgs/Odometry)."""

    t_ns: int
    parent: str
    child: str
    position_m: F64  # shape (3,)
    orientation_xyzw: F64  # shape (4,)
    source: str = ""


@dataclass(slots=True)
class LaserScan:
    """A planar scan (sensor_msgs/LaserScan); also the first echo of MultiEchoLaserScan."""

    t_ns: int
    frame_id: str
    angle_min_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    ranges_m: F64
    source: str = ""


@dataclass(slots=True)
class PointCloud:
    """Points in the sensor frame (sensor_msgs/PointCloud2, x y z fields)."""

    t_ns: int
    frame_id: str
    points_m: F64  # shape (N, 3)
    source: str = ""


@dataclass(slots=True)
class ScanRequest:
    """Host-to-robot: point the head laser at the square region around (x, y) in the world."""

    t_ns: int
    center_xy_m: F64  # shape (2,)
    size_m: float
    source: str = ""


Record = (JointState | FootForce | Range | Imu | Transform | Odometry | LaserScan | PointCloud
          | ScanRequest)

# Tie-break order within one timestamp: the state (joints, mounts, pose) a measurement needs comes
# before the measurement.
_KIND_ORDER: dict[type, int] = {
    Transform: 0, Odometry: 1, JointState: 2, Imu: 3, FootForce: 4, Range: 5, LaserScan: 6,
    PointCloud: 7, ScanRequest: 8,
}


KIND_RANKS: dict[type, int] = _KIND_ORDER
"""The tie-break rank of each record type (:func:`kind_order`): for columns of records."""


def kind_order(rec: Record) -> int:
    """Return the tie-break rank of a record's type within one timestamp."""
    return _KIND_ORDER[type(rec)]


def sort_key(rec: Record, arrival: int) -> tuple[int, int, int]:
    """Return the key that orders records: time, then sensor kind, then arrival index."""
    return (rec.t_ns, _KIND_ORDER[type(rec)], arrival)


@dataclass
class LogDefects:
    """What a reader noticed and skipped."""

    bytes_skipped: int = 0
    crc_errors: int = 0
    frames_decoded: int = 0
    time_backwards: int = 0
    notes: list[str] = field(default_factory=list)


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """Return a context in which Python's cyclic garbage collector does not run.

    For work that makes many objects that stay alive and form no reference cycle (records by
    the hundred thousand, a short command's modules and records): the collector would only
    scan them again and again. It runs again afterwards if it ran before.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
