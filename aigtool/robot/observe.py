"""Sensor models: measurement records -> rays and contacts in the world frame.

Pure functions over arrays: the pipeline gathers the records of one chunk, looks up the pose and
the joint angles each one needs, and calls these to get world-frame rays. Frames: the body pose
`pose` is the 4x4 transform odom <- base_link; a sensor mount `mount` is base_link <- sensor.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from aigtool.robot.head import HeadGeometry, head_beam

F64 = NDArray[np.float64]


def head_rays_world(pan_rad: F64, tilt_rad: F64, range_m: F64, poses: F64, head: HeadGeometry,
                    sensor: str) -> tuple[F64, F64]:
    """Return origins and hit points (N, 3) in the world of N head range readings.

    Parameters
    ----------
    pan_rad, tilt_rad : ndarray, shape (N,)
        Head angles at each reading.
    range_m : ndarray, shape (N,)
        Measured distance along the beam, metres.
    poses : ndarray, shape (N, 4, 4)
        Body pose odom <- base_link at each reading.
    head : HeadGeometry
    sensor : {"laser", "ir"}
        Which beam of the head took the readings.
    """
    origin_b, laser_dir, ir_dir = head_beam(pan_rad, tilt_rad, head, sensor)
    dir_b = laser_dir if sensor == "laser" else ir_dir
    assert dir_b is not None
    rot = poses[:, :3, :3]
    origin_w = np.einsum("nij,nj->ni", rot, origin_b) + poses[:, :3, 3]
    dir_w = np.einsum("nij,nj->ni", rot, dir_b)
    return origin_w, origin_w + dir_w * range_m[:, None]


def frame_rays_world(mount: F64, pose: F64, directions: F64, ranges_m: F64) -> tuple[F64, F64]:
    """Return the origin (3,) and hit points (N, 3) in the world of rays from one sensor frame.

    Parameters
    ----------
    mount : ndarray, shape (4, 4)
        base_link <- sensor frame.
    pose : ndarray, shape (4, 4)
        odom <- base_link.
    directions : ndarray, shape (N, 3)
        Unit ray directions in the sensor frame.
    ranges_m : ndarray, shape (N,)
    """
    world = pose @ mount
    origin = world[:3, 3].copy()
    ends = (directions * ranges_m[:, None]) @ world[:3, :3].T + origin
    return origin, ends


def scan_directions(angle_min_rad: float, angle_increment_rad: float, n: int) -> F64:
    """Return unit directions (n, 3) of a planar scan's beams in the scanner frame (z = 0)."""
    a = angle_min_rad + angle_increment_rad * np.arange(n, dtype=np.float64)
    return np.stack([np.cos(a), np.sin(a), np.zeros(n)], -1)


def valid_ranges(range_m: F64, lo_m: float | F64, hi_m: float | F64) -> NDArray[np.bool_]:
    """Return True where a reading is finite and within [lo_m, hi_m] (the sensor's valid range).

    The limits may be arrays of the readings' shape (each message's own limits).
    """
    r = np.asarray(range_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(r) & (r >= lo_m) & (r <= hi_m)


def speed_mps(t_ns: NDArray[np.int64], xy_m: F64, window_s: float = 0.5) -> F64:
    """Return the horizontal body speed at each pose sample over the preceding `window_s`.

    The speed at sample k is the distance from the last sample at least `window_s` older (or
    the first sample) to k, divided by their time difference; 0 where that difference is 0.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) == 0:
        return np.zeros(0)
    j = np.searchsorted(t, t - int(window_s * 1e9), side="right") - 1
    j = np.maximum(j, 0)
    dt = (t - t[j]) * 1e-9
    d = np.hypot(xy_m[:, 0] - xy_m[j, 0], xy_m[:, 1] - xy_m[j, 1])
    out = np.zeros(len(t))
    ok = dt > 0
    out[ok] = d[ok] / dt[ok]
    return out


def motion_status(speed: F64, max_speed_mps: float) -> F64:
    """Return the fuzzy motion status in [0, 1]: speed / maximum speed, clamped."""
    if not (max_speed_mps > 0 and math.isfinite(max_speed_mps)):
        raise ValueError(f"max_speed_mps must be > 0, got {max_speed_mps!r}")
    return np.clip(np.asarray(speed, dtype=np.float64) / max_speed_mps, 0.0, 1.0)


def motion_status_of_few(speed: list[float], max_speed_mps: float) -> F64:
    """Return ``motion_status(np.array(speed), max_speed_mps)`` for a few speeds, on floats.

    The same division, then the clamp as ``np.clip`` takes it (a NaN stays NaN, -0.0 stays
    -0.0): the same bits (``tests/test_fastpath.py``), without numpy's calls per value.
    """
    if not (max_speed_mps > 0 and math.isfinite(max_speed_mps)):
        raise ValueError(f"max_speed_mps must be > 0, got {max_speed_mps!r}")
    out = []
    for v in speed:
        m = v / max_speed_mps
        out.append(m if m != m else (0.0 if m < 0.0 else (1.0 if m > 1.0 else m)))
    return np.array(out, dtype=np.float64)
