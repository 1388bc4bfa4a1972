"""The typed frames of LAURON serial protocol v1, one dataclass per frame type."""

from __future__ import annotations

from dataclasses import dataclass

from numpy.typing import ArrayLike


@dataclass(frozen=True)
class JointFrame:
    """Joint encoder frame: the 20 angles of :data:`JOINT_NAMES`, radians, shape (20,)."""

    t_ns: int
    position_rad: ArrayLike


@dataclass(frozen=True)
class FootFrame:
    """Foot force frame: rows LF..RR (LEG_NAMES), columns x, y, z of the foot sensor frame, N."""

    t_ns: int
    force_n: ArrayLike  # shape (6, 3)


@dataclass(frozen=True)
class RangeFrame:
    """Laser or IR range frame, stamped with the head angles the reading was taken at."""

    t_ns: int
    sensor: str  # "laser" or "ir"
    pan_rad: float
    tilt_rad: float
    range_m: float
    min_range_m: float
    max_range_m: float
    field_of_view_rad: float = 0.0


@dataclass(frozen=True)
class ImuFrame:
    """Inertial box frame in imu_link: angular velocity (3,) rad/s, acceleration (3,) m/s^2."""

    t_ns: int
    angular_velocity_rps: ArrayLike
    linear_acceleration_mps2: ArrayLike


@dataclass(frozen=True)
class ScanRequestFrame:
    """Host-to-robot scan request: the square of side `size_m` around `center_xy_m` in odom."""

    t_ns: int
    center_xy_m: ArrayLike  # shape (2,)
    size_m: float


Frame = JointFrame | FootFrame | RangeFrame | ImuFrame | ScanRequestFrame
