"""Kinematics of the pan-tilt head: head angles <-> laser and IR beams in base_link.

The head (config ``robot.head``) turns about a vertical pan axis through the mount point; the
tilt axis is horizontal, ``tilt_offset_m`` in front of the pan axis along the panned x axis; the
sensors' origin lies ``sensor_offset_m`` from the tilt axis along the beam. So with
``e(pan, tilt) = (cos tilt cos pan, cos tilt sin pan, sin tilt)``::

    origin = mount + tilt_offset * (cos pan, sin pan, 0) + sensor_offset * e(pan, tilt)
    laser direction = e(pan, tilt)
    IR direction    = e(pan, tilt + ir_tilt_offset)

Pan is positive to the left (counter-clockwise seen from above), tilt is the beam's elevation
(negative looks down). Frames: ``head_base`` sits at the mount with base_link's axes (a static
transform); ``laser_link`` and ``ir_link`` sit at the sensor origin with x along their beam
(as sensor_msgs/Range expects) and y horizontal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from aigtool.config import HeadConfig

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["HeadGeometry", "beam_frame", "head_aim", "head_beams", "head_geometry"]


@dataclass(frozen=True)
class HeadGeometry:
    """The head's mount, offsets and joint limits (metres, radians, frame base_link)."""

    mount_m: tuple[float, float, float]
    tilt_offset_m: float
    sensor_offset_m: float
    pan_limit_rad: float
    tilt_min_rad: float
    tilt_max_rad: float
    ir_tilt_offset_rad: float

    def within_limits(self, pan_rad: ArrayLike, tilt_rad: ArrayLike) -> BoolArray:
        """Return True where pan and tilt lie within the head's joint limits."""
        pan = np.asarray(pan_rad, dtype=np.float64)
        tilt = np.asarray(tilt_rad, dtype=np.float64)
        return ((np.abs(pan) <= self.pan_limit_rad) & (tilt >= self.tilt_min_rad)
                & (tilt <= self.tilt_max_rad))


def head_geometry(head: HeadConfig) -> HeadGeometry:
    """Return the head geometry of a configuration's ``robot.head`` table."""
    return HeadGeometry(mount_m=(head.mount_x_m, head.mount_y_m, head.mount_z_m),
                        tilt_offset_m=head.tilt_offset_m, sensor_offset_m=head.sensor_offset_m,
                        pan_limit_rad=head.pan_limit_rad, tilt_min_rad=head.tilt_min_rad,
                        tilt_max_rad=head.tilt_max_rad,
                        ir_tilt_offset_rad=head.ir_tilt_offset_rad)


def _stack3(x: F64, y: F64, z: F64) -> F64:
    """Return ``np.stack([x, y, z], -1)`` of three float64 arrays of one shape (or scalars).

    Written into one array: for the one reading of a live frame ``np.stack`` cost more than
    the formulas around it; the same values, copied.
    """
    out = np.empty((*np.shape(x), 3))
    out[..., 0], out[..., 1], out[..., 2] = x, y, z
    return out


def _elevation_dir(pan: F64, tilt: F64) -> F64:
    cos_tilt = np.cos(tilt)
    return _stack3(cos_tilt * np.cos(pan), cos_tilt * np.sin(pan), np.sin(tilt))


def head_beams(pan_rad: ArrayLike, tilt_rad: ArrayLike,
               head: HeadGeometry) -> tuple[F64, F64, F64]:
    """Return the sensor origin and the laser and IR beam directions for head angles.

    Parameters
    ----------
    pan_rad, tilt_rad : array_like, broadcastable shapes (...)
        Head joint angles in radians.
    head : HeadGeometry

    Returns
    -------
    origin_m : ndarray, shape (..., 3)
        The sensors' origin in base_link, metres.
    laser_dir : ndarray, shape (..., 3)
        Unit direction of the laser beam in base_link.
    ir_dir : ndarray, shape (..., 3)
        Unit direction of the IR beam in base_link.
    """
    origin, laser, ir = head_beam(pan_rad, tilt_rad, head, "both")
    assert ir is not None
    return origin, laser, ir


def head_beam(pan_rad: ArrayLike, tilt_rad: ArrayLike, head: HeadGeometry, sensor: str
              ) -> tuple[F64, F64, F64 | None]:
    """Return :func:`head_beams`'s origin and the beam of `sensor` ("laser", "ir" or "both").

    The first two are the origin and the laser beam whatever `sensor` (the origin lies on the
    laser's beam); the third the IR beam, None for "laser" (not computed).
    """
    pan, tilt = np.broadcast_arrays(np.asarray(pan_rad, dtype=np.float64),
                                    np.asarray(tilt_rad, dtype=np.float64))
    laser = _elevation_dir(pan, tilt)
    ir = None if sensor == "laser" else _elevation_dir(pan, tilt + head.ir_tilt_offset_rad)
    swing = _stack3(np.cos(pan), np.sin(pan), np.zeros_like(pan))
    origin = np.asarray(head.mount_m) + head.tilt_offset_m * swing + head.sensor_offset_m * laser
    return origin, laser, ir


def beam_frame(pan_rad: ArrayLike, tilt_rad: ArrayLike, head: HeadGeometry,
               sensor: str = "laser") -> F64:
    """Return the 4x4 pose (..., 4, 4) of laser_link or ir_link in base_link.

    x is the beam, y the horizontal left of it, z completes a right-handed frame (up-ish).
    """
    pan, tilt = np.broadcast_arrays(np.asarray(pan_rad, dtype=np.float64),
                                    np.asarray(tilt_rad, dtype=np.float64))
    if sensor not in ("laser", "ir"):
        raise ValueError(f"beam_frame: sensor must be 'laser' or 'ir', got {sensor!r}")
    origin, laser, ir = head_beams(pan, tilt, head)
    x = laser if sensor == "laser" else ir
    y = np.stack([-np.sin(pan), np.cos(pan), np.zeros_like(pan)], -1)
    z = np.cross(x, y)
    out = np.zeros(pan.shape + (4, 4))
    out[..., :3, 0], out[..., :3, 1], out[..., :3, 2] = x, y, z
    out[..., :3, 3] = origin
    out[..., 3, 3] = 1.0
    return out


def head_aim(target_m: ArrayLike, head: HeadGeometry) -> tuple[F64, F64, BoolArray]:
    """Return the pan and tilt that point the laser beam through given points.

    Parameters
    ----------
    target_m : array_like, shape (..., 3)
        Points in base_link, metres.
    head : HeadGeometry

    Returns
    -------
    pan_rad, tilt_rad : ndarray, shape (...)
        Head angles. The beam stays in the vertical plane through the pan axis and passes
        through the tilt axis, so both come in closed form.
    feasible : ndarray, shape (...), bool
        True where the point lies in front of the sensor origin (further from the pan axis
        than the tilt axis and the sensor offset) and the angles are within the head limits.
    """
    p = np.asarray(target_m, dtype=np.float64) - np.asarray(head.mount_m)
    pan = np.arctan2(p[..., 1], p[..., 0])
    horiz = np.hypot(p[..., 0], p[..., 1]) - head.tilt_offset_m
    tilt = np.arctan2(p[..., 2], horiz)
    ahead = np.hypot(horiz, p[..., 2]) > head.sensor_offset_m
    return pan, tilt, ahead & (horiz > 0.0) & head.within_limits(pan, tilt)
