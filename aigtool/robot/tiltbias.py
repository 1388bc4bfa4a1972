"""The accelerometer's tilt offset, estimated while walking from the plane of the stance feet.

The rest calibration (:class:`aigtool.robot.pose.ImuAttitude`) removes an accelerometer bias
only when the accelerometer's gravity at rest lies within ``pose.rest_tilt_max_rad`` of the
attitude the feet give on level ground; a larger difference could be a sloping start as well as
a large bias, so it is left alone there. A bias is fixed in the body, a slope is not: once the
robot walks, the difference between the accelerometer's roll and pitch and those of the plane
through the stance feet (taken as level ground) is the bias wherever the feet stand on level
ground, and scatters where they stand on steps, slopes or uneven ground. So the difference the
rest found is kept as a candidate; if at least half of the first
:data:`TILT_DECIDE_SAMPLES` walking samples agree with it (within :data:`TILT_GATE_RAD`), the
ground the robot started on was level ground that recurs, and the candidate is the bias: from
then on the tilt offset is the median of the agreeing samples (steps and slopes fall outside
the gate and do not move it). Otherwise the start was sloping or uneven ground, and the
accelerometer is left as it is (docs/robot.md, "IMU biases beyond the rest calibration").

The median comes from a fixed histogram carried in a state array, so feeding the samples in
one piece or one by one gives the same estimate, bit for bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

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
