"""Rigid-body pose helpers: roll/pitch/yaw, quaternions (x, y, z, w), 4x4 homogeneous matrices.

Small pure functions shared by the simulator and the pose estimation. Every function takes and
returns float64 arrays and broadcasts over leading dimensions (``...``), so one call converts a
whole trajectory.

Conventions (docs/robot.md): right-handed frames; roll, pitch, yaw are the intrinsic Z-Y-X Tait-
Bryan angles of ROS (``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``), so positive pitch turns the nose
down and positive roll lifts the left side; quaternions are stored x, y, z, w like ROS messages
and returned with ``w >= 0``; a 4x4 pose ``T_parent_child`` maps child coordinates to parent
coordinates, ``p_parent = T @ [p_child, 1]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = [
    "compose", "invert_pose", "matrix_to_quat_xyzw", "matrix_to_rpy", "pose_from_quat",
    "pose_from_rpy", "pose_matrix", "pose_to_position_quat", "quat_multiply", "quat_slerp",
    "quat_xyzw_to_matrix", "quat_xyzw_to_rpy", "rot_x", "rot_y", "rot_z", "rpy_to_matrix",
    "rpy_to_quat_xyzw", "transform_points", "transform_vectors",
]


def _f64(a: ArrayLike) -> F64:
    return np.asarray(a, dtype=np.float64)


def rot_x(angle_rad: ArrayLike) -> F64:
    """Return the rotation matrices about x by `angle_rad`, shape (..., 3, 3)."""
    a = _f64(angle_rad)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(angle_rad: ArrayLike) -> F64:
    """Return the rotation matrices about y by `angle_rad`, shape (..., 3, 3)."""
    a = _f64(angle_rad)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(angle_rad: ArrayLike) -> F64:
    """Return the rotation matrices about z by `angle_rad`, shape (..., 3, 3)."""
    a = _f64(angle_rad)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def rpy_to_matrix(rpy_rad: ArrayLike) -> F64:
    """Return ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` for roll, pitch, yaw in the last axis.

    Parameters
    ----------
    rpy_rad : array_like, shape (..., 3)
        Roll, pitch, yaw in radians.

    Returns
    -------
    ndarray, shape (..., 3, 3), float64
    """
    r = _f64(rpy_rad)
    cr, sr = np.cos(r[..., 0]), np.sin(r[..., 0])
    cp, sp = np.cos(r[..., 1]), np.sin(r[..., 1])
    cy, sy = np.cos(r[..., 2]), np.sin(r[..., 2])
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return np.stack([np.stack(row, -1) for row in rows], -2)


def matrix_to_rpy(rot: ArrayLike) -> F64:
    """Return roll, pitch, yaw (radians, shape (..., 3)) of rotation matrices (..., 3, 3).

    Pitch lies in [-pi/2, pi/2]; at the gimbal lock (|pitch| = pi/2) roll is returned as 0 and
    the whole heading goes into yaw.
    """
    m = _f64(rot)
    pitch = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    # Away from the lock these are the textbook atan2 forms; at the lock cos(pitch) = 0 makes
    # both zero and the fallback below takes over.
    roll = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    yaw = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    lock = np.hypot(m[..., 0, 0], m[..., 1, 0]) < 1e-12
    roll = np.where(lock, 0.0, roll)
    yaw = np.where(lock, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), yaw)
    return np.stack([roll, pitch, yaw], -1)


def quat_xyzw_to_matrix(quat_xyzw: ArrayLike) -> F64:
    """Return the rotation matrices (..., 3, 3) of quaternions (..., 4) stored x, y, z, w.

    The quaternion need not be normalised; it is normalised first. A zero quaternion raises
    ValueError.
    """
    q = _f64(quat_xyzw)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0.0):
        raise ValueError("quat_xyzw_to_matrix: quat_xyzw has a zero quaternion")
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, -1) for row in rows], -2)


def matrix_to_quat_xyzw(rot: ArrayLike) -> F64:
    """Return unit quaternions x, y, z, w (shape (..., 4), w >= 0) of rotation matrices.

    Shepperd's method: the largest of the four candidate divisors is used, so the result is
    accurate for every rotation.
    """
    m = _f64(rot)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], \
        m[..., 1, 0] - m[..., 0, 1]
    s01, s02, s12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], \
        m[..., 1, 2] + m[..., 2, 1]
    # Candidate k has 4 * (its largest component) = sqrt(...) * 2 as divisor; rows are the
    # unnormalised (x, y, z, w) of each candidate times that divisor.
    diag = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                     1 - m00 - m11 + m22], -1)
    k = np.argmax(diag, axis=-1)
    cands = np.stack([
        np.stack([d21, d02, d10, diag[..., 0]], -1),
        np.stack([diag[..., 1], s01, s02, d21], -1),
        np.stack([s01, diag[..., 2], s12, d02], -1),
        np.stack([s02, s12, diag[..., 3], d10], -1),
    ], -2)
    q = np.take_along_axis(cands, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def rpy_to_quat_xyzw(rpy_rad: ArrayLike) -> F64:
    """Return unit quaternions x, y, z, w (shape (..., 4), w >= 0) of roll, pitch, yaw."""
    r = _f64(rpy_rad)
    hr, hp, hy = r[..., 0] / 2, r[..., 1] / 2, r[..., 2] / 2
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    q = np.stack([sr * cp * cy - cr * sp * sy,
                  cr * sp * cy + sr * cp * sy,
                  cr * cp * sy - sr * sp * cy,
                  cr * cp * cy + sr * sp * sy], -1)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def quat_xyzw_to_rpy(quat_xyzw: ArrayLike) -> F64:
    """Return roll, pitch, yaw (radians, shape (..., 3)) of quaternions x, y, z, w."""
    return matrix_to_rpy(quat_xyzw_to_matrix(quat_xyzw))


def quat_multiply(a_xyzw: ArrayLike, b_xyzw: ArrayLike) -> F64:
    """Return the Hamilton products ``a * b`` (rotation b first, then a), shape (..., 4)."""
    a, b = _f64(a_xyzw), _f64(b_xyzw)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], -1)


def quat_slerp(a_xyzw: ArrayLike, b_xyzw: ArrayLike, frac: ArrayLike) -> F64:
    """Return the spherical interpolation from `a` (frac 0) to `b` (frac 1), shape (..., 4).

    Takes the short way round (b is flipped if ``a . b < 0``); nearly equal quaternions are
    interpolated linearly and renormalised, where slerp's division would lose precision.
    """
    a, b = _f64(a_xyzw), _f64(b_xyzw)
    u = _f64(frac)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-9
    safe = np.where(near, 1.0, sin_t)
    wa = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    wb = np.where(near, u, np.sin(u * theta) / safe)
    q = wa * a + wb * b
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def pose_matrix(position_m: ArrayLike, rotation: ArrayLike) -> F64:
    """Return 4x4 poses (..., 4, 4) from positions (..., 3) and rotation matrices (..., 3, 3)."""
    p, r = _f64(position_m), _f64(rotation)
    shape = np.broadcast_shapes(p.shape[:-1], r.shape[:-2])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def pose_from_rpy(position_m: ArrayLike, rpy_rad: ArrayLike) -> F64:
    """Return 4x4 poses (..., 4, 4) from positions (..., 3) and roll, pitch, yaw (..., 3)."""
    return pose_matrix(position_m, rpy_to_matrix(rpy_rad))


def pose_from_quat(position_m: ArrayLike, quat_xyzw: ArrayLike) -> F64:
    """Return 4x4 poses (..., 4, 4) from positions (..., 3) and quaternions x, y, z, w."""
    return pose_matrix(position_m, quat_xyzw_to_matrix(quat_xyzw))


def pose_to_position_quat(pose: ArrayLike) -> tuple[F64, F64]:
    """Return the positions (..., 3) and quaternions x, y, z, w (..., 4) of 4x4 poses."""
    t = _f64(pose)
    return t[..., :3, 3].copy(), matrix_to_quat_xyzw(t[..., :3, :3])


def compose(a: ArrayLike, b: ArrayLike) -> F64:
    """Return ``a @ b``: the pose of frame c in frame a, given T_a_b and T_b_c, (..., 4, 4)."""
    return np.matmul(_f64(a), _f64(b))


def invert_pose(pose: ArrayLike) -> F64:
    """Return the inverse rigid transforms (..., 4, 4): ``T_b_a`` from ``T_a_b``.

    Uses the rigid structure (transpose the rotation) rather than a general matrix inverse.
    """
    t = _f64(pose)
    r_t = np.swapaxes(t[..., :3, :3], -1, -2)
    out = np.zeros(t.shape)
    out[..., :3, :3] = r_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", r_t, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def transform_points(pose: ArrayLike, points_m: ArrayLike) -> F64:
    """Return points (..., 3) mapped by 4x4 poses (..., 4, 4): ``R @ p + t``."""
    t, p = _f64(pose), _f64(points_m)
    return np.einsum("...ij,...j->...i", t[..., :3, :3], p) + t[..., :3, 3]


def transform_vectors(pose: ArrayLike, vectors: ArrayLike) -> F64:
    """Return direction vectors (..., 3) rotated by 4x4 poses (..., 4, 4), not translated."""
    t, v = _f64(pose), _f64(vectors)
    return np.einsum("...ij,...j->...i", t[..., :3, :3], v)
