"""The body's roll and pitch from the IMU: complementary filter, rest calibration, walking tilt.

:class:`ImuAttitude` blends the accelerometer's gravity with the gyro (a complementary filter).
Its biases are calibrated while the robot stands still on all feet at the start of the log
(:class:`aigtool.robot.pose.RestDetector` gives the feet's attitude there): the ground it
starts on is taken as level, as the world's origin is taken at its height (docs/robot.md).

The rest calibration removes an accelerometer bias only when the accelerometer's gravity at
rest lies within ``pose.rest_tilt_max_rad`` of the attitude the feet give on level ground; a
larger difference could be a sloping start as well as a large bias. A bias is fixed in the
body, a slope is not: once the robot walks, the difference between the accelerometer's roll
and pitch and those of the plane through the stance feet (taken as level ground) is the bias
wherever the feet stand on level ground, and scatters where they stand on steps, slopes or
uneven ground. So the difference the rest found is kept as a candidate; if at least half of
the first :data:`TILT_DECIDE_SAMPLES` walking samples agree with it (within
:data:`TILT_GATE_RAD`), the ground the robot started on was level ground that recurs, and the
candidate is the bias: from then on the tilt offset is the median of the agreeing samples
(steps and slopes fall outside the gate and do not move it). Otherwise the start was sloping
or uneven ground, and the accelerometer is left as it is (docs/robot.md, "IMU biases beyond
the rest calibration"). The median comes from a fixed histogram carried in a state array, so
feeding the samples in one piece or one by one gives the same estimate, bit for bit.

The kernel and the functions it inlines live in this one module: numba's cache of a kernel
is keyed on its own file, so an inlined function from another module could go stale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)

F64 = NDArray[np.float64]

COMPLEMENTARY_ALPHA_PER_S = 0.35
"""Share of the gyro-propagated attitude kept after one second (the accelerometer pulls the
rest towards gravity); short enough to follow slopes, long enough to ignore step jolts."""


REST_MIN_S = 0.5
"""A rest shorter than this calibrates nothing: too few samples to average the sensors' noise."""


TILT_BIN_RAD = 0.0005
"""Width of a histogram bin of the tilt difference: a tenth of the feet's calibration tilt."""
TILT_BINS = 1000
"""Bins per axis: differences of +-0.25 rad (a bias of 2.4 m/s^2); larger ones count at the edge."""
TILT_GATE_RAD = 0.010
"""A walking sample agrees with the rest when its tilt difference lies this close to the rest's
on both axes: the scatter of a walk on a floor is +-4 mrad (gait jolts, the tripods'
calibration tilts)."""
TILT_DECIDE_SAMPLES = 150
"""The decision falls after this many walking samples (three seconds at 50 Hz)."""
TILT_AGREE_MIN = 0.5
"""The rest's difference is taken as the bias when at least this share of them agrees."""
TILT_STATE_SIZE = 8 + 2 * TILT_BINS
"""The state: walking samples, roll offset, pitch offset, agreeing samples, decision (0 none
yet, 1 bias, -1 ground; NaN no candidate), the rest's roll and pitch difference, spare, then the
roll and pitch histograms of the agreeing samples."""

_MIN_PLANE_DET = 1e-4
"""Below this determinant of the plane fit's normal equations (m^4 for metres) the stance feet
span no plane: a tripod's spans about 0.25."""


def stance_plane_rp(feet_b_m: F64, stance: NDArray[np.bool_]) -> F64:
    """Return the roll and pitch (N, 2) of a body standing on level ground on its stance feet.

    For each of N joint samples the least-squares plane z = a + b x + c y through the soles in
    stance (base_link, `feet_b_m` (N, 6, 3)) gives the attitude as
    :func:`aigtool.robot.pose.feet_plane_rp` does for all six; NaN where fewer than three feet
    stand or they span no plane.
    """
    feet = np.asarray(feet_b_m, dtype=np.float64)
    w = np.asarray(stance, dtype=np.float64)
    n = len(feet)
    out = np.full((n, 2), np.nan)
    if n == 0:
        return out
    x, y, z = feet[..., 0], feet[..., 1], feet[..., 2]
    ones = np.ones_like(x)
    basis = np.stack([ones, x, y], -1)  # (N, 6, 3)
    normal = np.einsum("nk,nki,nkj->nij", w, basis, basis)
    rhs = np.einsum("nk,nki,nk->ni", w, basis, z)
    ok = (w.sum(axis=1) >= 3.0) & (np.linalg.det(normal) > _MIN_PLANE_DET)
    if not ok.any():
        return out
    coef = np.linalg.solve(normal[ok], rhs[ok][..., None])[..., 0]
    nrm = np.stack([-coef[:, 1], -coef[:, 2], np.ones(len(coef))], -1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    out[ok, 0] = np.arctan2(nrm[:, 1], nrm[:, 2])
    out[ok, 1] = np.arctan2(-nrm[:, 0], np.hypot(nrm[:, 1], nrm[:, 2]))
    return out


@numba.njit(inline="always")  # part of the attitude kernel: no call, no cache of its own
def _median_of_bins(state: F64, first: int, count: float) -> float:  # pragma: no cover
    half = 0.5 * count
    below = 0.0
    for b in range(TILT_BINS):
        h = state[first + b]
        if h > 0.0 and below + h >= half:
            return (b - 0.5 * TILT_BINS + (half - below) / h) * TILT_BIN_RAD
        below += h
    return (0.5 * TILT_BINS) * TILT_BIN_RAD


@numba.njit(inline="always")  # part of the attitude kernel: no call, no cache of its own
def tilt_offset_update(state: F64, d_roll: float, d_pitch: float) -> bool:  # pragma: no cover
    """Add one walking sample's tilt difference (accelerometer minus stance feet) to `state`.

    Returns True at the sample where the rest's difference is accepted as the bias (the offset
    starts to act there). Once accepted, the offsets (``state[1]``, ``state[2]``) are the
    medians of the agreeing samples; a rejected or absent candidate leaves them at zero.
    """
    if not state[4] >= 0.0:  # no candidate, or rejected
        return False
    state[0] += 1.0
    if abs(d_roll - state[5]) <= TILT_GATE_RAD and abs(d_pitch - state[6]) <= TILT_GATE_RAD:
        state[3] += 1.0
        for axis in range(2):
            d = d_roll if axis == 0 else d_pitch
            b = int(math.floor(d / TILT_BIN_RAD + 0.5 * TILT_BINS))
            state[8 + axis * TILT_BINS + min(max(b, 0), TILT_BINS - 1)] += 1.0
    accepted = False
    if state[4] == 0.0 and state[0] >= TILT_DECIDE_SAMPLES:
        accepted = state[3] >= TILT_AGREE_MIN * state[0]
        state[4] = 1.0 if accepted else -1.0
    if state[4] == 1.0:
        state[1] = _median_of_bins(state, 8, state[3])
        state[2] = _median_of_bins(state, 8 + TILT_BINS, state[3])
    return accepted


def new_tilt_state() -> F64:
    """Return the state of the walking estimate before any rest: no candidate, no offset."""
    state = np.zeros(TILT_STATE_SIZE)
    state[4] = np.nan
    return state


@numba.njit(cache=True)
def _attitude_kernel(t_ns: NDArray[np.int64], gyro: F64, accel: F64, rest_rp: F64,
                     plane_rp: F64, tilt_max: float, state: F64, offset: F64,
                     out_rp: F64, out_relevel: F64) -> None:  # pragma: no cover
    # state: [have, t_last_ns, roll, pitch, calibration (0 none yet, 1 collecting, 2 over),
    #         rest samples, t_rest_start_ns, gyro sum (3), accel sum (3), rest roll, pitch sums,
    #         gyro bias (3), accel bias (3), t_rest_end_ns, accelerometer calibrated (0/1)];
    # offset: the walking tilt estimate (above); out_relevel: the offset where it starts to act
    for i in range(t_ns.shape[0]):
        at_rest = not (math.isnan(rest_rp[i, 0]) or math.isnan(rest_rp[i, 1]))
        if at_rest and state[4] < 2.0:
            # standing still: sum the sensors (their means give the biases when the rest ends)
            if state[4] == 0.0:
                state[4] = 1.0
                state[6] = t_ns[i]
            state[5] += 1.0
            for c in range(3):
                state[7 + c] += gyro[i, c]
                state[10 + c] += accel[i, c]
            state[13] += rest_rp[i, 0]
            state[14] += rest_rp[i, 1]
            state[21] = t_ns[i]
        elif state[4] == 1.0:
            state[4] = 2.0
            n = state[5]
            if (state[21] - state[6]) * 1e-9 >= REST_MIN_S:
                # the gyro reads its bias at rest, on any ground
                for c in range(3):
                    state[15 + c] = state[7 + c] / n
                # gravity as the accelerometer should have seen it at the feet's attitude on
                # level ground; a larger tilt than a bias can explain means a sloping ground
                r0, p0 = state[13] / n, state[14] / n
                am = np.array([state[10] / n, state[11] / n, state[12] / n])
                g = math.sqrt(am[0] * am[0] + am[1] * am[1] + am[2] * am[2])
                up = np.array([-math.sin(p0), math.cos(p0) * math.sin(r0),
                               math.cos(p0) * math.cos(r0)])
                cos_tilt = (am[0] * up[0] + am[1] * up[1] + am[2] * up[2]) / max(g, 1e-12)
                tilt = math.acos(min(1.0, max(-1.0, cos_tilt)))
                if g > 0.0 and tilt <= tilt_max:
                    for c in range(3):
                        state[18 + c] = am[c] - g * up[c]
                    state[22] = 1.0
                    state[2] = r0
                    state[3] = p0
                elif g > 0.0:  # a candidate bias: walking on level ground will tell
                    offset[4] = 0.0
                    offset[5] = math.atan2(am[1], am[2]) - r0
                    offset[6] = math.atan2(-am[0], math.sqrt(am[1] ** 2 + am[2] ** 2)) - p0
        ax = accel[i, 0] - state[18]
        ay = accel[i, 1] - state[19]
        az = accel[i, 2] - state[20]
        gx = gyro[i, 0] - state[15]
        gy = gyro[i, 1] - state[16]
        gz = gyro[i, 2] - state[17]
        roll_a = math.atan2(ay, az)
        pitch_a = math.atan2(-ax, math.sqrt(ay * ay + az * az))
        if state[4] == 2.0 and state[22] == 0.0:
            # a rest left the accelerometer uncalibrated: the walk decides (module docstring)
            if not (math.isnan(plane_rp[i, 0]) or math.isnan(plane_rp[i, 1])) and \
                    tilt_offset_update(offset, roll_a - plane_rp[i, 0], pitch_a - plane_rp[i, 1]):
                # accepted: the filter restarts from the corrected attitude, the legs relevel
                out_relevel[i, 0], out_relevel[i, 1] = offset[1], offset[2]
                state[2] -= offset[1]
                state[3] -= offset[2]
            roll_a -= offset[1]
            pitch_a -= offset[2]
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
            droll = gx + math.sin(r) * math.tan(p) * gy + math.cos(r) * math.tan(p) * gz
            dpitch = math.cos(r) * gy - math.sin(r) * gz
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

    Calibration at rest: while the robot stands still at the start of the log (`rest_rp` given,
    see :class:`aigtool.robot.pose.RestDetector`) the samples are summed. When the rest ends, if
    it lasted at least :data:`REST_MIN_S`: the mean gyro reading is the gyro's bias; and if the
    mean specific force is within `rest_tilt_max_rad` of gravity at the attitude the feet give
    on level ground, the difference is the accelerometer's bias and the attitude restarts from
    the feet's. A larger difference may be a sloping start or a larger bias: only the gyro is
    calibrated, and the walk decides (the module docstring; `plane_rp_rad` of :meth:`update`).
    Both biases are subtracted from every later sample. Only the accelerometer bias across
    gravity is observable this way, which is the part that tilts the attitude.
    """

    mount_rotation: F64 = field(default_factory=lambda: np.eye(3))
    rest_tilt_max_rad: float = 0.02
    _state: F64 = field(default_factory=lambda: np.zeros(23))
    _tilt: F64 = field(default_factory=new_tilt_state)
    relevel_rad: F64 = field(default_factory=lambda: np.zeros((0, 2)))
    """After :meth:`update`: per sample, the roll and pitch offset where the walking estimate
    first acts (the attitude jumps by minus it there), NaN elsewhere."""

    @property
    def gyro_bias_rps(self) -> F64:
        """Return the gyro bias found at rest (zero before or without a calibration), base_link."""
        return self._state[15:18].copy()

    @property
    def accel_bias_mps2(self) -> F64:
        """Return the accelerometer bias found at rest (zero before or without one), base_link."""
        return self._state[18:21].copy()

    @property
    def calibrated(self) -> tuple[bool, bool]:
        """Return whether the gyro and the accelerometer have been calibrated at rest."""
        done = self._state[4] == 2.0 and (self._state[21] - self._state[6]) * 1e-9 >= REST_MIN_S
        return bool(done), bool(self._state[22] == 1.0)

    @property
    def plane_needed(self) -> bool:
        """Return whether a later :meth:`update` may read its `plane_rp_rad` at all.

        False once the rest is over and either calibrated the accelerometer or left no
        candidate bias for the walk to decide on (none, or rejected): the kernel then never
        reads the stance feet's attitude again, and a caller need not compute it.
        """
        s, tilt = self._state, self._tilt
        return not (s[4] == 2.0 and (s[22] == 1.0 or not tilt[4] >= 0.0))

    @property
    def walking_tilt_offset_rad(self) -> F64:
        """Return the roll and pitch offset of the accelerometer estimated while walking.

        Zero unless a rest left the accelerometer uncalibrated and the walk after it agreed
        with the rest's difference (the module docstring).
        """
        return self._tilt[1:3].copy()

    def update(self, t_ns: NDArray[np.int64], gyro_rps: F64, accel_mps2: F64,
               rest_rp_rad: F64 | None = None, plane_rp_rad: F64 | None = None) -> F64:
        """Return roll and pitch (N, 2) in radians after each of N IMU samples (frame base_link).

        `rest_rp_rad` (N, 2): the feet's roll and pitch where the robot stands still at the
        start of the log, NaN elsewhere; None: no rest calibration. `plane_rp_rad` (N, 2): the
        stance feet's roll and pitch on level ground (:func:`stance_plane_rp`) at each sample,
        NaN where they span no plane; None: not known (no walking estimate).
        """
        g = np.ascontiguousarray(gyro_rps @ self.mount_rotation.T, dtype=np.float64)
        a = np.ascontiguousarray(accel_mps2 @ self.mount_rotation.T, dtype=np.float64)
        rest, plane = (np.full((len(t_ns), 2), np.nan) if x is None
                       else np.ascontiguousarray(x, dtype=np.float64)
                       for x in (rest_rp_rad, plane_rp_rad))
        out = np.empty((len(t_ns), 2))
        self.relevel_rad = np.full((len(t_ns), 2), np.nan)
        _attitude_kernel(np.ascontiguousarray(t_ns, dtype=np.int64), g, a, rest, plane,
                         float(self.rest_tilt_max_rad), self._state, self._tilt, out,
                         self.relevel_rad)
        return out
