"""Body pose estimation: leg odometry with the IMU's attitude, and lookups in TF and odometry.

Leg odometry (the LAURON case, no pose in the log): feet in stance are held fixed in the world.
At every joint-state sample the sole positions in base_link (forward kinematics) of the legs that
were in stance at the previous sample and still are, matched with their world anchors, give the
body pose: roll and pitch come from the IMU (gravity in the accelerometer, smoothed with the
gyro by a complementary filter); yaw and the translation from a least-squares fit of the stance
feet (2D Kabsch on the yaw-free rotated feet). Without an IMU a full 3D Kabsch fit gives the
rotation. A leg that touches down gets its anchor from the pose at that moment; at an
instantaneous exchange of supporting feet the body moves on by its last displacement.

The IMU's biases are calibrated while the robot stands still on all feet at the start of the
log (:class:`RestDetector`, :class:`aigtool.robot.attitude.ImuAttitude`): the ground it starts
on is taken as level, as the world's origin is taken at its height (docs/robot.md).

All kernels run over arrays of samples and carry their state between calls, so feeding a log in
one piece or frame by frame gives the same poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)

# re-exported: the attitude is part of the pose estimate
from aigtool.robot.attitude import ImuAttitude  # noqa: F401
from aigtool.robot.transforms import matrix_to_rpy, rpy_to_matrix

F64 = NDArray[np.float64]

REST_FOOT_TOL_M = 0.002
"""At rest no sole moves farther than this (in base_link) from where it stood when the rest
began: a few encoder steps at the length of a leg."""


def feet_plane_rp(feet_b_m: F64) -> tuple[float, float]:
    """Return the roll and pitch (radians) of a body standing on level ground on these soles.

    A least-squares plane z = a + b x + c y through the soles (K >= 3, base_link); its upward
    normal is the world's z axis seen from the body. NaN when the soles do not span a plane.
    """
    f = np.asarray(feet_b_m, dtype=np.float64)
    design = np.column_stack([np.ones(len(f)), f[:, 0], f[:, 1]])
    if len(f) < 3 or np.linalg.matrix_rank(design) < 3:
        return math.nan, math.nan
    _a, b, c = np.linalg.lstsq(design, f[:, 2], rcond=None)[0]
    n = np.array([-b, -c, 1.0])
    n /= np.linalg.norm(n)
    return math.atan2(n[1], n[2]), math.atan2(-n[0], math.hypot(n[1], n[2]))


@dataclass
class RestDetector:
    """Whether the robot stands still at the start of the log, with the attitude its feet give.

    The rest begins at the first joint sample with every foot loaded, provided no sole has
    moved since the log's first joint sample, and lasts while every foot stays loaded and no
    sole moves more than :data:`REST_FOOT_TOL_M` from where it stood when the rest began. It
    happens once: a log that starts walking has none, and a stop later on is not one (the
    ground under it need not be level). The ground the robot starts on is taken as level, as
    the world's origin is taken at its height (docs/robot.md).
    """

    phase: int = 0  # 0 before the first loaded sample, 1 at rest, 2 over (or never)
    first: F64 | None = None
    feet: F64 | None = None
    rp: tuple[float, float] = (math.nan, math.nan)

    def update(self, feet_b_m: F64, stance: NDArray[np.bool_]) -> F64:
        """Return the feet's roll and pitch (N, 2) at joint samples at rest, NaN elsewhere."""
        if self.phase == 2:  # over: nothing to look at (the common case, every joint sample)
            return np.full((len(feet_b_m), 2), np.nan)
        feet = np.asarray(feet_b_m, dtype=np.float64)
        st = np.asarray(stance, dtype=np.bool_)
        n = len(feet)
        out = np.full((n, 2), np.nan)
        if self.phase == 2 or n == 0:
            return out
        if self.first is None:
            self.first = feet[0].copy()
        start = 0
        if self.phase == 0:
            full = st.all(axis=1)
            moved = np.linalg.norm(feet - self.first, axis=2).max(axis=1) > REST_FOOT_TOL_M
            bad = moved | (st.any(axis=1) & ~full)
            i_bad = int(np.argmax(bad)) if bad.any() else n
            i_full = int(np.argmax(full)) if full.any() else n
            if i_bad <= i_full and i_bad < n:
                self.phase = 2
                return out
            if i_full == n:
                return out
            self.phase = 1
            self.feet = feet[i_full].copy()
            self.rp = feet_plane_rp(self.feet)
            start = i_full
        assert self.feet is not None
        ok = st[start:].all(axis=1) & (np.linalg.norm(feet[start:] - self.feet, axis=2)
                                       .max(axis=1) <= REST_FOOT_TOL_M)
        if math.isnan(self.rp[0]):
            ok[:] = False
        end = int(np.argmin(ok)) if not ok.all() else len(ok)
        out[start:start + end] = self.rp
        if end < len(ok):
            self.phase = 2
        return out


@numba.njit(cache=True)
def _rot_rp(roll: float, pitch: float) -> F64:  # pragma: no cover - compiled
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    out = np.empty((3, 3))
    # Ry(pitch) @ Rx(roll)
    out[0, 0], out[0, 1], out[0, 2] = cp, sp * sr, sp * cr
    out[1, 0], out[1, 1], out[1, 2] = 0.0, cr, -sr
    out[2, 0], out[2, 1], out[2, 2] = -sp, cp * sr, cp * cr
    return out


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _fit_yaw(p_w: F64, q_r: F64, yaw: float) -> float:  # pragma: no cover - compiled
    """Return the yaw that best turns the feet `q_r` (k, 3) onto their anchors `p_w` (2D Kabsch).

    `q_r` are the soles in base_link already turned by roll and pitch; only x and y count. A
    degenerate fit (all feet in one point) keeps `yaw`.
    """
    k = p_w.shape[0]
    cp = np.zeros(2)
    cq = np.zeros(2)
    for j in range(k):
        cp[0] += p_w[j, 0]
        cp[1] += p_w[j, 1]
        cq[0] += q_r[j, 0]
        cq[1] += q_r[j, 1]
    cp /= k
    cq /= k
    s_cross = 0.0
    s_dot = 0.0
    for j in range(k):
        qx, qy = q_r[j, 0] - cq[0], q_r[j, 1] - cq[1]
        px, py = p_w[j, 0] - cp[0], p_w[j, 1] - cp[1]
        s_cross += qx * py - qy * px
        s_dot += qx * px + qy * py
    if s_dot * s_dot + s_cross * s_cross > 1e-12:
        yaw = math.atan2(s_cross, s_dot)
    return yaw


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _fit_rotation(p_w: F64, q_b: F64) -> F64:  # pragma: no cover - compiled
    """Return the rotation (3, 3) that best turns the feet `q_b` (k, 3) onto `p_w` (3D Kabsch)."""
    k = p_w.shape[0]
    cp3 = np.zeros(3)
    cq3 = np.zeros(3)
    for j in range(k):
        cp3 += p_w[j]
        cq3 += q_b[j]
    cp3 /= k
    cq3 /= k
    h = (q_b - cq3).T @ (p_w - cp3)
    u, _s, vt = np.linalg.svd(h)
    d = np.linalg.det(vt.T @ u.T)
    dm = np.eye(3)
    dm[2, 2] = 1.0 if d >= 0 else -1.0
    return vt.T @ dm @ u.T


@numba.njit(cache=True)
def _leg_odometry_kernel(feet_b: F64, stance: NDArray[np.bool_], rp: F64, pose: F64,
                         anchors: F64, anchored: NDArray[np.bool_], yaw_state: F64,
                         step_state: F64, out: F64) -> None:  # pragma: no cover - compiled
    n_legs = feet_b.shape[1]
    for i in range(feet_b.shape[0]):
        have_rp = not (math.isnan(rp[i, 0]) or math.isnan(rp[i, 1]))
        # pairs of (anchor in world, foot in body) for legs anchored and still in stance
        use = np.zeros(n_legs, dtype=np.bool_)
        k = 0
        n_anchored = 0
        for leg in range(n_legs):
            if anchored[leg]:
                n_anchored += 1
                if stance[i, leg]:
                    use[leg] = True
                    k += 1
        if k >= 1:
            p_w = np.empty((k, 3))
            q_b = np.empty((k, 3))
            j = 0
            for leg in range(n_legs):
                if use[leg]:
                    p_w[j] = anchors[leg]
                    q_b[j] = feet_b[i, leg]
                    j += 1
            if have_rp or k < 3:
                if have_rp:
                    r_rp = _rot_rp(rp[i, 0], rp[i, 1])
                else:
                    # keep the previous roll and pitch: strip the yaw off the current rotation
                    cy, sy = math.cos(yaw_state[0]), math.sin(yaw_state[0])
                    rz_t = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])
                    r_rp = rz_t @ pose[:3, :3].copy()
                q_r = q_b @ r_rp.T
                yaw = _fit_yaw(p_w, q_r, yaw_state[0]) if k >= 2 else yaw_state[0]
                cy, sy = math.cos(yaw), math.sin(yaw)
                rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
                rot = rz @ r_rp
                yaw_state[0] = yaw
            else:
                rot = _fit_rotation(p_w, q_b)
                yaw_state[0] = math.atan2(rot[1, 0], rot[0, 0])
            t = np.zeros(3)
            for j in range(k):
                t += p_w[j] - rot @ q_b[j]
            t /= k
            for c in range(3):
                step_state[c] = t[c] - pose[c, 3]
            pose[:3, :3] = rot
            pose[:3, 3] = t
        else:
            if have_rp:
                cy, sy = math.cos(yaw_state[0]), math.sin(yaw_state[0])
                rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
                pose[:3, :3] = rz @ _rot_rp(rp[i, 0], rp[i, 1])
            if n_anchored > 0:
                # an instantaneous exchange of supporting feet: none of the feet that carried
                # the body is still down (the force flags lag the lift-off, so those feet are
                # already swinging) and the new ones have no anchor yet; the body moves on by
                # its last sample's displacement, and the new feet are anchored from there
                for c in range(3):
                    pose[c, 3] += step_state[c]
        # anchors follow the stance flags of this sample
        for leg in range(n_legs):
            if stance[i, leg]:
                if not anchored[leg]:
                    anchors[leg] = pose[:3, :3].copy() @ feet_b[i, leg] + pose[:3, 3]
                    anchored[leg] = True
            else:
                anchored[leg] = False
        out[i] = pose


@dataclass
class LegOdometry:
    """Body pose in the world from stance feet held fixed (state carried between calls).

    The world origin is the body's start: x = y = 0, yaw 0, and z such that the lowest stance
    foot of the first sample stands at z = 0 (the ground the robot starts on). When the
    attitude turns out to have been off by a known tilt (the accelerometer's offset found while
    walking, :mod:`aigtool.robot.attitude`), :meth:`relevel` sets that origin and the anchored
    feet as the corrected attitude would have.
    """

    n_legs: int = 6
    started: bool = False
    pose: F64 = field(default_factory=lambda: np.eye(4))
    anchors: F64 = field(default_factory=lambda: np.zeros((6, 3)))
    anchored: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(6, dtype=np.bool_))
    yaw: F64 = field(default_factory=lambda: np.zeros(1))
    step: F64 = field(default_factory=lambda: np.zeros(3))
    first_feet: F64 | None = None  # the soles and the attitude that set the origin
    first_loaded: NDArray[np.bool_] | None = None
    first_rp: F64 = field(default_factory=lambda: np.full(2, np.nan))  # NaN: set level

    def update(self, feet_b_m: F64, stance: NDArray[np.bool_], rp_rad: F64,
               relevel_rad: F64 | None = None) -> F64:
        """Return body poses (N, 4, 4) in the world for N joint samples.

        Parameters
        ----------
        feet_b_m : ndarray, shape (N, 6, 3)
            Sole positions in base_link from the joint encoders, metres.
        stance : ndarray of bool, shape (N, 6)
            Which feet are loaded (force above the contact threshold) at each sample.
        rp_rad : ndarray, shape (N, 2)
            IMU roll and pitch at each sample; NaN where there is no IMU.
        relevel_rad : ndarray, shape (N, 2), optional
            Where not NaN, the roll and pitch by which `rp_rad` was found too large up to this
            sample: :meth:`relevel` runs before the sample.
        """
        feet = np.ascontiguousarray(feet_b_m, dtype=np.float64)
        st = np.ascontiguousarray(stance, dtype=np.bool_)
        rp = np.ascontiguousarray(rp_rad, dtype=np.float64)
        if len(feet) and not self.started:
            self.started = True
            r0 = np.eye(3)
            if not np.isnan(rp[0]).any():
                r0 = _rot_rp(float(rp[0, 0]), float(rp[0, 1]))
                self.first_rp = rp[0].copy()
            down = feet[0] @ r0.T
            loaded = st[0] if st[0].any() else np.ones(self.n_legs, dtype=np.bool_)
            self.first_feet, self.first_loaded = feet[0].copy(), loaded.copy()
            self.pose[:3, :3] = r0
            self.pose[:3, 3] = (0.0, 0.0, -float(down[loaded, 2].min()))
        out = np.empty((len(feet), 4, 4))
        if relevel_rad is None:
            cuts = []
        elif len(relevel_rad) <= 32:  # a few samples: no numpy call for the usual none
            cuts = [k for k, v in enumerate(relevel_rad[:, 0].tolist()) if not math.isnan(v)]
        else:
            cuts = np.flatnonzero(~np.isnan(relevel_rad[:, 0])).tolist()
        start = 0
        for stop in [*cuts, len(feet)]:
            if stop > start:
                _leg_odometry_kernel(feet[start:stop], st[start:stop], rp[start:stop],
                                     self.pose, self.anchors, self.anchored, self.yaw,
                                     self.step, out[start:stop])
            if stop < len(feet):
                assert relevel_rad is not None
                self.relevel(relevel_rad[stop])
            start = stop
        return out

    def relevel(self, delta_rp_rad: F64) -> None:
        """Correct the attitude so far by minus `delta_rp_rad` (roll, pitch); return None.

        The body keeps its place; its rotation and the anchored feet turn about it. Its height
        loses what the tilt added over the walk so far (the feet's stroke seen under a tilted
        body: the tilt times the distance, docs/robot.md), and moves to where the first
        sample's lowest foot stands under the corrected attitude, as if the attitude had been
        right from the start.
        """
        if self.first_feet is None or self.first_loaded is None:
            return
        d = np.asarray(delta_rp_rad, dtype=np.float64)
        dz = 0.0
        if not np.isnan(self.first_rp).any():  # the origin came from the IMU's attitude
            q0 = self.first_feet[self.first_loaded]
            r_old = rpy_to_matrix([self.first_rp[0], self.first_rp[1], 0.0])
            r_new = rpy_to_matrix([self.first_rp[0] - d[0], self.first_rp[1] - d[1], 0.0])
            dz = float((q0 @ r_old.T)[:, 2].min() - (q0 @ r_new.T)[:, 2].min())
        roll, pitch, yaw = matrix_to_rpy(self.pose[:3, :3])
        # the height the tilt added while the feet carried the body back by the walk so far
        # (body frame): roll d0 raises it by d0 per metre to the left, pitch d1 lowers it by
        # d1 per metre ahead
        walk = self.pose[:2, 3]
        ahead = math.cos(yaw) * walk[0] + math.sin(yaw) * walk[1]
        left = -math.sin(yaw) * walk[0] + math.cos(yaw) * walk[1]
        dz += float(d[1] * ahead - d[0] * left)
        rot = rpy_to_matrix([roll - d[0], pitch - d[1], yaw])
        turn = rot @ self.pose[:3, :3].T
        t = self.pose[:3, 3].copy()
        sel = self.anchored
        self.anchors[sel] = t + (self.anchors[sel] - t) @ turn.T
        self.anchors[sel, 2] += dz
        self.pose[:3, :3] = rot
        self.pose[2, 3] += dz
