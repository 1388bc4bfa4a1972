"""Body pose estimation: leg odometry with the IMU's attitude, and lookups in TF and odometry.

Leg odometry (the LAURON case, no pose in the log): feet in stance are held fixed in the world.
At every joint-state sample the sole positions in base_link (forward kinematics) of the legs that
were in stance at the previous sample and still are, matched with their world anchors, give the
body pose: roll and pitch come from the IMU (gravity in the accelerometer, smoothed with the
gyro by a complementary filter); yaw and the translation from a least-squares fit of the stance
feet (2D Kabsch on the yaw-free rotated feet). Without an IMU a full 3D Kabsch fit gives the
rotation. A leg that touches down gets its anchor from the pose at that moment.

All kernels run over arrays of samples and carry their state between calls, so feeding a log in
one piece or frame by frame gives the same poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

COMPLEMENTARY_ALPHA_PER_S = 0.35
"""Share of the gyro-propagated attitude kept after one second (the accelerometer pulls the
rest towards gravity); short enough to follow slopes, long enough to ignore step jolts."""


@numba.njit(cache=True)
def _attitude_kernel(t_ns: NDArray[np.int64], gyro: F64, accel: F64, state: F64,
                     out_rp: F64) -> None:  # pragma: no cover - compiled
    # state: [have, t_last_ns, roll, pitch]
    for i in range(t_ns.shape[0]):
        ax, ay, az = accel[i, 0], accel[i, 1], accel[i, 2]
        roll_a = math.atan2(ay, az)
        pitch_a = math.atan2(-ax, math.sqrt(ay * ay + az * az))
        if state[0] == 0.0:
            roll, pitch = roll_a, pitch_a
            state[0] = 1.0
        else:
            dt = (t_ns[i] - state[1]) * 1e-9
            if dt < 0.0:
                dt = 0.0
            if dt > 1.0:
                dt = 1.0
            # body rates to Euler rates (Z-Y-X), then the complementary blend
            r, p = state[2], state[3]
            cp = math.cos(p)
            if abs(cp) < 1e-6:
                cp = 1e-6
            droll = gyro[i, 0] + math.sin(r) * math.tan(p) * gyro[i, 1] \
                + math.cos(r) * math.tan(p) * gyro[i, 2]
            dpitch = math.cos(r) * gyro[i, 1] - math.sin(r) * gyro[i, 2]
            keep = COMPLEMENTARY_ALPHA_PER_S ** dt
            roll = keep * (r + droll * dt) + (1.0 - keep) * roll_a
            pitch = keep * (p + dpitch * dt) + (1.0 - keep) * pitch_a
        state[1] = t_ns[i]
        state[2] = roll
        state[3] = pitch
        out_rp[i, 0] = roll
        out_rp[i, 1] = pitch


@dataclass
class ImuAttitude:
    """Roll and pitch of the body from accelerometer and gyro (complementary filter).

    `mount_rotation` rotates IMU-frame vectors into base_link (from /tf_static or identity).
    """

    mount_rotation: F64 = field(default_factory=lambda: np.eye(3))
    _state: F64 = field(default_factory=lambda: np.zeros(4))

    def update(self, t_ns: NDArray[np.int64], gyro_rps: F64, accel_mps2: F64) -> F64:
        """Return roll and pitch (N, 2) in radians after each of N IMU samples (frame base_link)."""
        g = np.ascontiguousarray(gyro_rps @ self.mount_rotation.T, dtype=np.float64)
        a = np.ascontiguousarray(accel_mps2 @ self.mount_rotation.T, dtype=np.float64)
        out = np.empty((len(t_ns), 2))
        _attitude_kernel(np.ascontiguousarray(t_ns, dtype=np.int64), g, a, self._state, out)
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


@numba.njit(cache=True)
def _leg_odometry_kernel(feet_b: F64, stance: NDArray[np.bool_], rp: F64, pose: F64,
                         anchors: F64, anchored: NDArray[np.bool_], yaw_state: F64,
                         out: F64) -> None:  # pragma: no cover - compiled
    n_legs = feet_b.shape[1]
    for i in range(feet_b.shape[0]):
        have_rp = not (math.isnan(rp[i, 0]) or math.isnan(rp[i, 1]))
        # pairs of (anchor in world, foot in body) for legs anchored and still in stance; at an
        # instantaneous exchange of supporting feet (none of them stays down) the feet that
        # were down until now stand in, since they have only just begun to lift
        use = np.zeros(n_legs, dtype=np.bool_)
        k = 0
        for leg in range(n_legs):
            if anchored[leg] and stance[i, leg]:
                use[leg] = True
                k += 1
        if k == 0:
            for leg in range(n_legs):
                if anchored[leg]:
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
                yaw = yaw_state[0]
                if k >= 2:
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
                cy, sy = math.cos(yaw), math.sin(yaw)
                rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
                rot = rz @ r_rp
                yaw_state[0] = yaw
            else:
                # full 3D Kabsch fit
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
                rot = vt.T @ dm @ u.T
                yaw_state[0] = math.atan2(rot[1, 0], rot[0, 0])
            t = np.zeros(3)
            for j in range(k):
                t += p_w[j] - rot @ q_b[j]
            t /= k
            pose[:3, :3] = rot
            pose[:3, 3] = t
        elif have_rp:
            cy, sy = math.cos(yaw_state[0]), math.sin(yaw_state[0])
            rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
            pose[:3, :3] = rz @ _rot_rp(rp[i, 0], rp[i, 1])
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
    foot of the first sample stands at z = 0 (the ground the robot starts on).
    """

    n_legs: int = 6
    started: bool = False
    pose: F64 = field(default_factory=lambda: np.eye(4))
    anchors: F64 = field(default_factory=lambda: np.zeros((6, 3)))
    anchored: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(6, dtype=np.bool_))
    yaw: F64 = field(default_factory=lambda: np.zeros(1))

    def update(self, feet_b_m: F64, stance: NDArray[np.bool_], rp_rad: F64) -> F64:
        """Return body poses (N, 4, 4) in the world for N joint samples.

        Parameters
        ----------
        feet_b_m : ndarray, shape (N, 6, 3)
            Sole positions in base_link from the joint encoders, metres.
        stance : ndarray of bool, shape (N, 6)
            Which feet are loaded (force above the contact threshold) at each sample.
        rp_rad : ndarray, shape (N, 2)
            IMU roll and pitch at each sample; NaN where there is no IMU.
        """
        feet = np.ascontiguousarray(feet_b_m, dtype=np.float64)
        st = np.ascontiguousarray(stance, dtype=np.bool_)
        rp = np.ascontiguousarray(rp_rad, dtype=np.float64)
        if len(feet) and not self.started:
            self.started = True
            r0 = np.eye(3)
            if not np.isnan(rp[0]).any():
                r0 = _rot_rp(float(rp[0, 0]), float(rp[0, 1]))
            down = feet[0] @ r0.T
            loaded = st[0] if st[0].any() else np.ones(self.n_legs, dtype=np.bool_)
            self.pose[:3, :3] = r0
            self.pose[:3, 3] = (0.0, 0.0, -float(down[loaded, 2].min()))
        out = np.empty((len(feet), 4, 4))
        _leg_odometry_kernel(feet, st, rp, self.pose, self.anchors, self.anchored, self.yaw, out)
        return out
