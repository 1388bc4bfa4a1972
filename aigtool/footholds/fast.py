"""Alg. 1 and eq. 4-6 for one lift-off in one compiled call: the decision before every step.

:func:`foot_map` and :func:`decide` are written for clarity, about sixty numpy calls on a
7 x 7 map, and a live session waits for them before each leg's line goes out
(docs/performance.md, "Live: where the latency goes"). :func:`decide_at` gives the same
:class:`~aigtool.footholds.decide.Decision` from one compiled kernel that reads L's columns
from the base map's blocks (Alg. 1 as :func:`aigtool.grid.elevation.column_elevation` gives
it, each column's walk down stopping at its surface) and runs eq. 4-6 on it: the same IEEE
operations in the same order, bit for bit (``tests/footholds/test_fast.py`` checks it against
:func:`foot_map` and :func:`decide` on random maps and on a walk's). Where the global map must
fill columns outside the base map's window, or an input is not finite, it hands over to the
vectorised functions.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.footholds.decide import (
    AIM_SHIFT,
    EDGE_FACTOR,
    EDGE_JUMP_M,
    EDGE_RULE,
    MIN_DEFINED_SHARE,
    Decision,
    decide,
)
from aigtool.footholds.footmap import FootMap, foot_map, foot_map_cells

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.globalmap import GlobalMap

__all__ = ["decide_at"]

F64 = npt.NDArray[np.float64]
_DBL_MAX = float(np.finfo(np.float64).max)


_CONSTS = np.array([MIN_DEFINED_SHARE, EDGE_JUMP_M, EDGE_FACTOR,
                    1.0 if EDGE_RULE == "range" else 0.0, AIM_SHIFT])
"""The rules of decide.py as the kernel's ``consts`` argument: passed, so that numba's cache of
the kernel (keyed on this file) never holds stale values of them."""
_CONSTS.flags.writeable = False


@numba.njit(cache=True, nogil=True)
def _pairwise_sum(a, n):  # type: ignore[no-untyped-def]
    """Return numpy's sum of ``a[:n]`` (n <= 128: eight partial sums, as ``np.add.reduce``)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
    r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
    i = 8
    while i < n - (n % 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _map_credibility(elev, cred, min_share):  # type: ignore[no-untyped-def]
    """Return (cred(L), defined cells) as map_credibility(cred, isfinite(elev)) gives cred(L)."""
    size = elev.shape[0] * elev.shape[1]
    c_def = np.empty(size)
    k = 0
    n_def = 0
    for i in range(elev.shape[0]):
        for j in range(elev.shape[1]):
            if np.isfinite(elev[i, j]):
                n_def += 1
                if not np.isnan(cred[i, j]):
                    c_def[k] = cred[i, j]
                    k += 1
    if k == 0 or k < min_share * size:
        return 0.0, n_def
    mean = _pairwise_sum(c_def, k) / k
    s = np.sort(c_def[:k])
    mid = k // 2
    median = s[mid] if k % 2 else (s[mid - 1] + s[mid]) / 2.0
    return min(mean, median), n_def


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _at_edge(elev, i, j, jump_m, range_rule):  # type: ignore[no-untyped-def]
    """Return edge_factors' test for defined cell [i, j]: a jump to a neighbour, or the range."""
    e = elev[i, j]
    jump = False
    hi = e
    lo = e
    for a in range(max(i - 1, 0), min(i + 2, elev.shape[0])):
        for b in range(max(j - 1, 0), min(j + 2, elev.shape[1])):
            v = elev[a, b]
            if abs(v - e) > jump_m:
                jump = True
            if v > hi:
                hi = v
            if v < lo:
                lo = v
    return jump or (range_rule and hi - lo > jump_m)


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _aim(elev, bi, bj, jump_m, aim_shift):  # type: ignore[no-untyped-def]
    """Return aim_offset's (dx, dy) of cell [bi, bj] in cells (times cell_m by the caller)."""
    e = elev[bi, bj]
    pi = 0.0
    pj = 0.0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            a, b = bi + di, bj + dj
            if (di or dj) and 0 <= a < elev.shape[0] and 0 <= b < elev.shape[1] and \
                    abs(elev[a, b] - e) > jump_m:
                pi -= di
                pj -= dj
    return np.sign(pi) * aim_shift, np.sign(pj) * aim_shift


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _fill_from_blocks(cells, table, bgeom, geom, res, res_z, gz_lo, gz_hi, occ_min, o0, o1,
                      cell_m, elev, cred):  # type: ignore[no-untyped-def]
    """Return the cell centres (cx, cy) and whether every column lies in the window; fill L.

    Each cell of L gets Alg. 1 of the base-map column under its centre, ``floor(c / res)``,
    as :func:`~aigtool.grid.elevation.column_elevation` reads it from the block store
    (``cells``, ``table``, ``bgeom``; the window's ``geom``): the centre height of the highest
    cell in ``[gz_lo, gz_hi]`` with ``occ >= occ_min`` and its cred; NaN and 0 for none. The
    walk down a column stops at that cell (the newest time, which L does not keep, is not
    looked for), and a block never touched is all fresh, so it is skipped unless a fresh cell
    counts as occupied. When a column lies outside the window, nothing is filled.
    """
    n = elev.shape[0]
    m = elev.shape[1]
    cx = np.empty(n)
    cy = np.empty(m)
    sx = np.empty(n, dtype=np.int64)
    sy = np.empty(m, dtype=np.int64)
    ox, oy, oz = geom[0], geom[1], geom[2]
    nx, ny, nz = geom[3], geom[4], geom[5]
    inside = True
    for i in range(n):
        cx[i] = o0 + (i + 0.5) * cell_m
        g = np.int64(math.floor(cx[i] / res))
        inside = inside and ox <= g < ox + nx
        sx[i] = g % nx
    for j in range(m):
        cy[j] = o1 + (j + 0.5) * cell_m
        g = np.int64(math.floor(cy[j] / res))
        inside = inside and oy <= g < oy + ny
        sy[j] = g % ny
    if not inside:
        return cx, cy, False
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    lbc = lx + ly + lz
    mz = (1 << lz) - 1
    z_top = min(gz_hi, oz + nz - 1)
    z_bot = max(gz_lo, oz)
    fresh_counts = np.float64(np.float32(0.5)) >= occ_min
    for i in range(n):
        for j in range(m):
            tcol = ((sx[i] >> lx) * bgeom[4] + (sy[j] >> ly)) * bgeom[5]
            fcol = ((sx[i] & ((1 << lx) - 1)) << (ly + lz)) | ((sy[j] & ((1 << ly) - 1)) << lz)
            h = np.nan
            c = 0.0
            for gz in range(z_top, z_bot - 1, -1):
                sz = gz % nz
                p = np.int64(table[tcol + (sz >> lz)])
                if p == 0 and not fresh_counts:
                    continue
                rec = cells[(p << lbc) | fcol | (sz & mz)]
                if np.float64(rec.occ) >= occ_min:
                    h = (gz + 0.5) * res_z
                    c = np.float64(rec.cred)
                    break
            elev[i, j] = h
            cred[i, j] = c if np.isfinite(h) else 0.0
    return cx, cy, True


@numba.njit(inline="always")  # part of the kernel: no call, no cache of its own
def _eq456(elev, cred, cx, cy, px, py, wx, wy, workspace_m, edge, consts, ints, floats):  # type: ignore[no-untyped-def]
    """Run eq. 4-6 on L (`elev`, `cred`, cell centres `cx`, `cy`): fill `ints`, `floats`.

    ``ints`` gets (n_defined, chosen i, chosen j) (-1, -1 for none); ``floats`` gets (cred_L,
    aim dx, aim dy) (the aim in cells). Each step in the order of the vectorised function it
    must equal bit for bit (decide, choose, _best_cell).
    """
    jump_m, factor, range_rule = consts[1], consts[2], consts[3] != 0.0
    n, m = elev.shape
    floats[0], ints[0] = _map_credibility(elev, cred, consts[0])
    dist = np.empty((n, m))
    d_max = -np.inf
    for i in range(n):
        for j in range(m):
            d = np.hypot(cx[i] - px, cy[j] - py)
            dist[i, j] = d
            if d > d_max or np.isnan(d):
                d_max = d
    # the workspace: chosen within it when a defined cell lies there
    use_ws = edge and workspace_m > 0.0 and np.isfinite(wx) and np.isfinite(wy)
    any_reach = False
    for i in range(n if use_ws else 0):
        for j in range(m):
            if np.isfinite(elev[i, j]) and np.hypot(cx[i] - wx, cy[j] - wy) <= workspace_m:
                any_reach = True
    best, best_s, best_d = -1, -np.inf, np.inf
    for i in range(n):
        for j in range(m):
            if not np.isfinite(elev[i, j]) or (any_reach and not np.hypot(
                    cx[i] - wx, cy[j] - wy) <= workspace_m):
                continue
            w = 1.0 if d_max <= 0.0 else 1.0 / (1.0 + dist[i, j] / d_max)
            if edge:
                w = w * (factor if _at_edge(elev, i, j, jump_m, range_rule) else 1.0)
            c = cred[i, j]  # np.nan_to_num
            if np.isnan(c):
                c = 0.0
            elif c == np.inf:
                c = _DBL_MAX
            elif c == -np.inf:
                c = -_DBL_MAX
            sc = c * w
            d = dist[i, j]
            # the highest score, ties to the nearest, then to the lower flat index
            if best < 0 or sc > best_s or (sc == best_s and d < best_d):
                best, best_s, best_d = i * m + j, sc, d
    ints[1] = best // m if best >= 0 else -1
    ints[2] = best % m if best >= 0 else -1
    floats[1], floats[2] = 0.0, 0.0
    if best >= 0 and edge:
        floats[1], floats[2] = _aim(elev, best // m, best % m, jump_m, consts[4])


# The arguments of the kernel come packed: numba's dispatcher pays for each argument of a call
# (its type looked up), and a lift-off's decision waits for it (docs/performance.md).
_A_PX, _A_PY, _A_PZ, _A_CELL, _A_RES, _A_RES_Z, _A_DOWN, _A_UP, _A_OCC_MIN, _A_WX, _A_WY, \
    _A_WS, _A_EDGE = range(13)


@numba.njit(cache=True, nogil=True)
def _decide_at_kernel(cells, table, bgeom, geom, args, consts, elev, cred, ints, floats):  # type: ignore[no-untyped-def]
    """Fill L (`elev`, `cred`) from the base map's blocks and run eq. 4-6 on it, in place.

    ``args`` holds the float arguments (the ``_A_*`` positions: P_v, the cells of L and of the
    base map, the reach, ``occ_min``, the workspace, edge or not); ``consts`` the rules of
    decide.py (:data:`_CONSTS`). L's origin is P_v's x, y less half its side, its cell centres
    ``o + (i + 0.5) * cell_m``, its height range P_v's z less the reach down to it plus the
    reach up, in whole cells as :func:`~aigtool.grid.elevation.z_range_cells` gives them.
    ``ints`` gets (n_defined, chosen i, chosen j, inside): inside 0 when a column of L lies
    outside the base map's window (nothing else is then filled); ``floats`` gets (cred_L,
    chosen x, chosen y, chosen z, origin x, origin y, z_lo, z_hi).
    """
    n = elev.shape[0]
    px, py, pz = args[_A_PX], args[_A_PY], args[_A_PZ]
    cell_m, res_z = args[_A_CELL], args[_A_RES_Z]
    o0 = px - n * cell_m / 2.0
    o1 = py - n * cell_m / 2.0
    z_lo = pz - args[_A_DOWN]
    z_hi = pz + args[_A_UP]
    floats[4], floats[5], floats[6], floats[7] = o0, o1, z_lo, z_hi
    gz_lo = np.int64(math.ceil(z_lo / res_z - 0.5))
    gz_hi = np.int64(math.floor(z_hi / res_z - 0.5))
    cx, cy, inside = _fill_from_blocks(cells, table, bgeom, geom, args[_A_RES], res_z, gz_lo,
                                       gz_hi, args[_A_OCC_MIN], o0, o1, cell_m, elev, cred)
    ints[3] = 1 if inside else 0
    if not inside:
        return
    edge = args[_A_EDGE] != 0.0
    _eq456(elev, cred, cx, cy, px, py, args[_A_WX], args[_A_WY], args[_A_WS], edge, consts,
           ints, floats)
    ci, cj = ints[1], ints[2]
    if ci < 0:
        floats[1], floats[2], floats[3] = np.nan, np.nan, np.nan
        return
    ax, ay = floats[1], floats[2]
    floats[1], floats[2], floats[3] = cx[ci], cy[cj], elev[ci, cj]
    if edge:
        floats[1] += ax * cell_m
        floats[2] += ay * cell_m


# (map_size_m, cell_m) -> the cells of a side of L (foot_map_cells, checked once)
_CELLS: dict[tuple[float, float], int] = {}


def decide_at(base_map: BaseMap | None, global_map: GlobalMap | None, nominal_m: F64, *,
              map_size_m: float, cell_m: float, reach_up_m: float, reach_down_m: float,
              cred_min: float, k_l: str, index: int, t_ns: int, leg: str, step_xy_m: F64,
              workspace_xy_m: F64 | None, workspace_m: float) -> Decision:
    """Return ``decide(foot_map(...), nominal_m, ...)`` for the foot map around `nominal_m`.

    The parameters are those of :func:`~aigtool.footholds.footmap.foot_map` (the centre and
    foot height taken from `nominal_m`, P_v) and :func:`~aigtool.footholds.decide.decide`.
    """
    px, py, pz = nominal_m.tolist()[:3] if isinstance(nominal_m, np.ndarray) else \
        (float(nominal_m[0]), float(nominal_m[1]), float(nominal_m[2]))
    ws = workspace_xy_m
    ws_arr = (np.full(2, np.nan) if ws is None
              else np.asarray(ws, dtype=np.float64).reshape(2).copy())
    if (base_map is not None and k_l in ("paper", "edge")
            and math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)
            and reach_up_m >= 0 and reach_down_m >= 0):
        key = (map_size_m, cell_m)
        n = _CELLS.get(key)
        if n is None:
            n = _CELLS[key] = foot_map_cells(map_size_m, cell_m)
        wx, wy = ws_arr.tolist()
        store = base_map.blocks
        args = np.array([px, py, pz, cell_m, base_map.resolution_m[0], base_map.resolution_m[2],
                         reach_down_m, reach_up_m, base_map.occ_min, wx, wy, workspace_m,
                         1.0 if k_l == "edge" else 0.0], dtype=np.float64)
        elev = np.empty((n, n))
        cred = np.empty((n, n))
        ints = np.empty(4, dtype=np.int64)
        floats = np.empty(8)
        _decide_at_kernel(store.cells, store.table, store.bgeom, base_map.window.geom(), args,
                          _CONSTS, elev, cred, ints, floats)
        n_def, ci, cj, inside = ints.tolist()
        if inside:
            cred_l, x, y, z, o0, o1, z_lo, z_hi = floats.tolist()
            fmap = FootMap(elev, cred, np.array([o0, o1]), float(cell_m), (z_lo, z_hi))
            return Decision(index=int(index), t_ns=int(t_ns), leg=str(leg),
                            nominal_m=np.asarray(nominal_m, dtype=np.float64).copy(),
                            chosen_m=np.array([x, y, z]), cred_l=cred_l,
                            scan_request=bool(cred_l <= cred_min), n_defined=int(n_def),
                            n_cells=n * n, chosen_cell=None if ci < 0 else (ci, cj),
                            foot_map=fmap,
                            step_xy_m=np.asarray(step_xy_m, dtype=np.float64).copy(),
                            workspace_xy_m=ws_arr)
    # the global map fills columns outside the window, or an input is not finite
    fmap = foot_map(base_map, global_map, nominal_m[:2], float(nominal_m[2]),
                    map_size_m=map_size_m, cell_m=cell_m, reach_up_m=reach_up_m,
                    reach_down_m=reach_down_m)
    return decide(fmap, nominal_m, cred_min=cred_min, k_l=k_l, index=index, t_ns=t_ns,
                  leg=leg, step_xy_m=step_xy_m, workspace_xy_m=ws, workspace_m=workspace_m)
