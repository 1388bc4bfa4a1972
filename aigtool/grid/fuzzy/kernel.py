"""The hot path of the fuzzy gains: :func:`k_gains` reads a compiled table in numba code.

Called once per updated cell by the grid's kernel (:mod:`aigtool.grid.integrate`), which
compiles it in; inside a batch of many cells it calls :func:`k_gains_batch` with the batch's
constants from :func:`gains_prep` instead (the same bits, less work per cell). The layout of
the table's int buffer is defined here, by named constants that
:mod:`.table` packs with: numba freezes them into the machine code, so they must live in the
file that keys this function's cache, and the grid kernel's cache key hashes them too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)

__all__ = ["gains_prep", "k_gains", "k_gains_batch", "k_gains_many"]

# ---------------------------------------------------------------- table layout
# The int buffer of a GainTable (:mod:`.table`) starts with the table header. Offsets marked
# (int) point into the int buffer, those marked (float) into the float buffer.
H_FORMAT = 0  # TABLE_FORMAT
H_KINDS = 1  # sensor kinds (rows of the slice maps)
H_COUNTS = 2  # count rows: prior measurements 0 .. count_top
H_SENSOR_ROWS = 3  # n_sensors rows: 0 .. N_SENSOR_KINDS
H_CRED_SLICE = 4  # (int) stage-1 slice of (kind, count), shape (kinds, counts)
H_GAIN_SLICE = 5  # (int) stage-2 slice of (kind, count, n_sensors)
H_STAGES = 6  # (int) 6 and 7: the headers of stage 1 (k_cred) and stage 2 (k_in)
HEAD_SIZE = 8
# A stage header.
S_SEPARABLE = 0  # 1: separable 1D tables, 0: a 2D grid
S_SLICES = 1  # number of slices
S_NA = 2  # knots of the first axis' 1D table
S_NB = 3  # knots of the second axis' 1D table
S_VALUES_A = 4  # (float) (slices, 2, n_a) area and moment over the first axis
S_VALUES_B = 5  # (float) (slices, 2, n_b) area and moment over the second axis
S_CONST = 6  # (float) (slices, 2) area and moment of neither axis
S_AXIS = 7  # (float) (2, 3) axis records
S_GRID = 8  # (float) (slices, grid_na, grid_nb) values of a 2D grid
S_GRID_NA = 9
S_GRID_NB = 10
STAGE_HEAD_SIZE = 11
# An axis record (float), the second axis' record follows the first.
AX_LO = 0  # first knot
AX_HI = 1  # last knot
AX_SCALE = 2  # knot intervals per unit
AX_SIZE = 3


@numba.njit(cache=True, inline="always")
def _lerp(fbuf: Any, off: int, n: int, lo: float, scale: float, s: int, x: float
          ) -> tuple[float, float]:
    # (area, moment) of slice s at x from a (slices, 2, n) block at `off` on uniform knots.
    # Clamping instead of early returns: those made numba's code several times slower.
    u = (x - lo) * scale
    if u != u:  # NaN
        u = 0.0
    u = min(max(u, 0.0), n - 1.0)
    i = min(int(u), n - 2)
    w = u - i
    v = off + 2 * s * n + i
    a0 = fbuf[v]
    m0 = fbuf[v + n]
    return a0 + w * (fbuf[v + 1] - a0), m0 + w * (fbuf[v + n + 1] - m0)


@numba.njit(cache=True, inline="always")
def _stage(fbuf: Any, ibuf: Any, base: int, s: int, xa: float, xb: float) -> float:
    # One stage's output for slice s at the continuous inputs (xa, xb).
    ax = ibuf[base + S_AXIS]
    bx = ax + AX_SIZE  # the second axis' record
    if ibuf[base + S_SEPARABLE] == 1:
        aa, ma = _lerp(fbuf, ibuf[base + S_VALUES_A], ibuf[base + S_NA], fbuf[ax + AX_LO],
                       fbuf[ax + AX_SCALE], s, xa)
        ab, mb = _lerp(fbuf, ibuf[base + S_VALUES_B], ibuf[base + S_NB], fbuf[bx + AX_LO],
                       fbuf[bx + AX_SCALE], s, xb)
        c = ibuf[base + S_CONST] + 2 * s  # (area, moment) of slice s
        return (fbuf[c + 1] + ma + mb) / (fbuf[c] + aa + ab)
    na = ibuf[base + S_GRID_NA]
    nb = ibuf[base + S_GRID_NB]
    u = (xa - fbuf[ax + AX_LO]) * fbuf[ax + AX_SCALE]
    v = (xb - fbuf[bx + AX_LO]) * fbuf[bx + AX_SCALE]
    if u != u:
        u = 0.0
    if v != v:
        v = 0.0
    u = min(max(u, 0.0), na - 1.0)
    v = min(max(v, 0.0), nb - 1.0)
    i = min(int(u), na - 2)
    j = min(int(v), nb - 2)
    wu = u - i
    wv = v - j
    g = ibuf[base + S_GRID] + (s * na + i) * nb + j
    return ((1.0 - wu) * ((1.0 - wv) * fbuf[g] + wv * fbuf[g + 1])
            + wu * ((1.0 - wv) * fbuf[g + nb] + wv * fbuf[g + nb + 1]))


@numba.njit(cache=True)
def k_gains(args: tuple[Any, Any], kind: int, motion: float, neigh: float, count: int,
            age_ms: float, n_sensors: int) -> tuple[float, float]:
    """Return (k_cred, k_in) in [0, 1] for one measurement, read from a compiled table.

    Parameters
    ----------
    args : tuple
        ``GainTable.kernel_args``, passed unchanged.
    kind : int
        Sensor kind of the measurement (``SENSOR_LASER`` ... ``SENSOR_SCANNER``).
    motion : float
        Body speed / maximum speed, in [0, 1]; 0 = at rest. Clamped to its universe.
    neigh : float
        Neighbourhood term of eq. 3, in [0, 1]; 0 = the neighbours agree. Clamped.
    count : int
        Number of prior measurements of the cell (0 for a fresh cell); clamped to the table.
    age_ms : float
        Milliseconds since the cell's last measurement (huge for a never-measured cell);
        clamped to the age universe.
    n_sensors : int
        Number of distinct sensor kinds that contributed before, 0..4 (clamped).
    """
    fbuf, ibuf = args
    if kind < 0 or kind >= ibuf[H_KINDS]:
        raise ValueError("k_gains: sensor kind out of range")
    n_count = ibuf[H_COUNTS]
    n_srows = ibuf[H_SENSOR_ROWS]
    c = min(max(count, 0), n_count - 1)
    s = min(max(n_sensors, 0), n_srows - 1)
    s1 = ibuf[ibuf[H_CRED_SLICE] + kind * n_count + c]
    s2 = ibuf[ibuf[H_GAIN_SLICE] + (kind * n_count + c) * n_srows + s]
    k_cred = _stage(fbuf, ibuf, ibuf[H_STAGES], s1, motion, neigh)
    k_in = _stage(fbuf, ibuf, ibuf[H_STAGES + 1], s2, k_cred, age_ms)
    return k_cred, k_in


# ---------------------------------------------------------------- one batch at a time
# Inside a batch the sensor kind and the motion are fixed, so the first stage's lerp over its
# first axis (motion) and every header look-up are the same for all its cells. `gains_prep`
# computes them once; `k_gains_batch` then does the rest with the same operations in the same
# order as `k_gains`, so it returns the same bits (exact by construction; tested).


@numba.njit(cache=True)
def gains_prep(args: tuple[Any, Any], kind: int, motion: float) -> Any:
    """Return the batch constants of :func:`k_gains` for one sensor kind and motion.

    The result goes to :func:`k_gains_batch` unchanged. For tables that are not separable it
    only marks them so, and :func:`k_gains_batch` calls :func:`k_gains`.
    """
    fbuf, ibuf = args
    if kind < 0 or kind >= ibuf[H_KINDS]:
        raise ValueError("k_gains: sensor kind out of range")
    b1 = ibuf[H_STAGES]
    b2 = ibuf[H_STAGES + 1]
    n_slices = ibuf[b1 + S_SLICES]
    separable = ibuf[b1 + S_SEPARABLE] == 1 and ibuf[b2 + S_SEPARABLE] == 1
    ax1 = ibuf[b1 + S_AXIS]
    ax2 = ibuf[b2 + S_AXIS]
    pre = np.zeros(2 * n_slices)
    if separable:
        for s in range(n_slices):
            aa, ma = _lerp(fbuf, ibuf[b1 + S_VALUES_A], ibuf[b1 + S_NA], fbuf[ax1 + AX_LO],
                           fbuf[ax1 + AX_SCALE], s, motion)
            c = ibuf[b1 + S_CONST] + 2 * s
            # The left-hand parts of `_stage`'s numerator and denominator, as it adds them.
            pre[2 * s] = fbuf[c + 1] + ma
            pre[2 * s + 1] = fbuf[c] + aa
    n_count = ibuf[H_COUNTS]
    n_srows = ibuf[H_SENSOR_ROWS]
    ints = (np.int64(separable), n_count, n_srows, ibuf[H_CRED_SLICE] + kind * n_count,
            ibuf[H_GAIN_SLICE] + kind * n_count * n_srows, ibuf[b1 + S_VALUES_B],
            ibuf[b1 + S_NB], ibuf[b2 + S_VALUES_A], ibuf[b2 + S_NA], ibuf[b2 + S_VALUES_B],
            ibuf[b2 + S_NB], ibuf[b2 + S_CONST])
    bx1 = ax1 + AX_SIZE
    bx2 = ax2 + AX_SIZE
    floats = (fbuf[bx1 + AX_LO], fbuf[bx1 + AX_SCALE], fbuf[ax2 + AX_LO], fbuf[ax2 + AX_SCALE],
              fbuf[bx2 + AX_LO], fbuf[bx2 + AX_SCALE])
    return pre, ints, floats


@numba.njit(inline="always")
def k_gains_batch(args: tuple[Any, Any], prep: Any, kind: int, motion: float, neigh: float,
                  count: int, age_ms: float, n_sensors: int) -> tuple[float, float]:
    """Return :func:`k_gains` ``(args, kind, motion, ...)`` bit for bit, using its `prep`.

    `prep` is :func:`gains_prep` ``(args, kind, motion)`` of the same `kind` and `motion`.
    """
    pre, ints, floats = prep
    (separable, n_count, n_srows, cred_row, gain_row, vb1, nb1, va2, na2, vb2, nb2,
     const2) = ints
    if separable == 0:
        return k_gains(args, kind, motion, neigh, count, age_ms, n_sensors)
    fbuf, ibuf = args
    lo_b1, sc_b1, lo_a2, sc_a2, lo_b2, sc_b2 = floats
    c = min(max(count, 0), n_count - 1)
    s = min(max(n_sensors, 0), n_srows - 1)
    s1 = ibuf[cred_row + c]
    s2 = ibuf[gain_row + c * n_srows + s]
    ab, mb = _lerp(fbuf, vb1, nb1, lo_b1, sc_b1, s1, neigh)
    k_cred = (pre[2 * s1] + mb) / (pre[2 * s1 + 1] + ab)
    aa2, ma2 = _lerp(fbuf, va2, na2, lo_a2, sc_a2, s2, k_cred)
    ab2, mb2 = _lerp(fbuf, vb2, nb2, lo_b2, sc_b2, s2, age_ms)
    cc = const2 + 2 * s2
    k_in = (fbuf[cc + 1] + ma2 + mb2) / (fbuf[cc] + aa2 + ab2)
    return k_cred, k_in


# ---------------------------------------------------------------- many cells at a time
# The same arithmetic as `k_gains_batch`, for the cells of a batch in one call. An array handed
# to an inlined helper costs an atomic reference-count increment and decrement per call, and
# numba's pruning pass leaves them in a loop that branches (the memo below), so the loop reads
# the table itself and its inlined helpers take scalars only (docs/performance.md, "Grid
# insertion vs OctoMap").


@numba.njit(inline="always")
def _knot(n: int, lo: float, scale: float, x: float) -> tuple[int, float]:
    # (i, w): the knot interval of x on n uniform knots and the weight inside it, as `_lerp`.
    u = (x - lo) * scale
    if u != u:  # NaN
        u = 0.0
    u = min(max(u, 0.0), n - 1.0)
    i = min(int(u), n - 2)
    return i, u - i


@numba.njit(nogil=True)
def k_gains_many(args: tuple[Any, Any], prep: Any, kind: int, motion: float, io: Any,
                 stride: int, j0: int, j1: int) -> None:
    """Return None after replacing the gains' inputs of rows `j0` .. `j1` - 1 of `io` by gains.

    Row j of the float64 array `io` starts at ``j * stride`` and holds (neigh, count, age_ms,
    n_sensors); its first two values become (k_cred, k_in), the bits of :func:`k_gains`
    ``(args, kind, motion, neigh, int(count), age_ms, int(n_sensors))``. `prep` is
    :func:`gains_prep` ``(args, kind, motion)``. A row whose inputs equal the previous row's
    (bit for bit; consecutive cells of a ray often have them) reuses its gains.
    """
    fbuf, ibuf = args
    pre, ints, floats = prep
    (separable, n_count, n_srows, cred_row, gain_row, vb1, nb1, va2, na2, vb2, nb2,
     const2) = ints
    lo_b1, sc_b1, lo_a2, sc_a2, lo_b2, sc_b2 = floats
    last_neigh, last_count, last_age, last_ns = -1.0, np.int64(-1), -1.0, np.int64(-1)
    k_cred, k_in = 0.0, 0.0
    for j in range(j0, j1):
        r = j * stride
        neigh = io[r]
        count = np.int64(io[r + 1])
        age_ms = io[r + 2]
        n_sensors = np.int64(io[r + 3])
        if not (neigh == last_neigh and count == last_count and age_ms == last_age
                and n_sensors == last_ns):
            last_neigh, last_count, last_age, last_ns = neigh, count, age_ms, n_sensors
            if separable == 0:
                k_cred, k_in = k_gains(args, kind, motion, neigh, count, age_ms, n_sensors)
            else:
                c = min(max(count, 0), n_count - 1)
                s = min(max(n_sensors, 0), n_srows - 1)
                s1 = ibuf[cred_row + c]
                s2 = ibuf[gain_row + c * n_srows + s]
                # _lerp of stage 1's second axis at neigh, then stage 2's two axes
                i, w = _knot(nb1, lo_b1, sc_b1, neigh)
                v = vb1 + 2 * s1 * nb1 + i
                a0 = fbuf[v]
                m0 = fbuf[v + nb1]
                ab, mb = a0 + w * (fbuf[v + 1] - a0), m0 + w * (fbuf[v + nb1 + 1] - m0)
                k_cred = (pre[2 * s1] + mb) / (pre[2 * s1 + 1] + ab)
                i, w = _knot(na2, lo_a2, sc_a2, k_cred)
                v = va2 + 2 * s2 * na2 + i
                a0 = fbuf[v]
                m0 = fbuf[v + na2]
                aa2, ma2 = a0 + w * (fbuf[v + 1] - a0), m0 + w * (fbuf[v + na2 + 1] - m0)
                i, w = _knot(nb2, lo_b2, sc_b2, age_ms)
                v = vb2 + 2 * s2 * nb2 + i
                a0 = fbuf[v]
                m0 = fbuf[v + nb2]
                ab2, mb2 = a0 + w * (fbuf[v + 1] - a0), m0 + w * (fbuf[v + nb2 + 1] - m0)
                cc = const2 + 2 * s2
                k_in = (fbuf[cc + 1] + ma2 + mb2) / (fbuf[cc] + aa2 + ab2)
        io[r] = k_cred
        io[r + 1] = k_in
