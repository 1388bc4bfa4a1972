"""Measurement batches into the base map: DDA free space, the batch rule, eq. 1-3 with fuzzy gains.

One call integrates one **batch** = one sensor message (design.md section 3):

* :func:`integrate_rays`: rays of one sensor kind at one time with one motion value, every ray
  ending in a hit (a single laser/IR reading is a batch of one ray; a scan or point cloud is one
  batch of many rays);
* :func:`integrate_foot`: one foot contact (obs = 1 at the sole cell, obs = 0 for the cells the
  foot occupies directly above it).

The kernel works in phases so that a batch is order-independent inside itself:

1. **gather**: walk every ray with an exact 3D DDA (Amanatides and Woo) over the anisotropic grid,
   clipped to the window, and record each touched cell once in a list; a per-cell mark byte holds
   its observation (1 = free, 3 = hit), so a hit wins over a pass-through whatever the ray order;
2. **compute**: for every listed cell, from the occ and cred of the grid before the batch, the
   neighbourhood term of eq. 3 over the six face neighbours inside the window, the meta inputs,
   the fuzzy gains (:func:`aigtool.grid.fuzzy.k_gains`) and the new occ, cred of eq. 1-2 (float64
   arithmetic, stored float32); the meta (count + 1 saturating, t_last = t_ns, mask |= 1 <<
   kind) and the mark byte are written right away, as no other cell's update reads them;
3. **write**: the new occ and cred.

The kernels call :func:`aigtool.grid.fuzzy.k_gains` directly (a gain function passed as a value
would make numba refuse to cache them); everything the gains depend on comes in through
``GainTable.kernel_args``. Their numba cache entries carry a digest of the code of the modules
they inline (``fuzzy``, ``raycast``), so editing those recompiles them (:func:`_make_kernels`).
"""

from __future__ import annotations

import hashlib
import math
import types
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
import numpy.typing as npt

from aigtool.grid import fuzzy, raycast
from aigtool.grid.fuzzy import N_SENSOR_KINDS, SENSOR_FOOT, k_gains
from aigtool.grid.index import MAX_COORD_M
from aigtool.grid.raycast import _CODE_SHIFT, _FLAT_MASK, _gather_foot, _gather_rays, _grow

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.basemap import BaseMap

__all__ = ["AGE_NEVER_MS", "BatchStats", "integrate_batches", "integrate_foot", "integrate_rays"]

AGE_NEVER_MS = 1.0e12
"""Age in ms passed to the gains for a cell that was never measured (the table clamps it)."""


@dataclass(frozen=True)
class BatchStats:
    """What one batch did to the base map.

    Attributes
    ----------
    cells_updated : int
        Distinct cells that received an observation (``hits + free``).
    hits : int
        Distinct cells updated with obs = 1.
    free : int
        Distinct cells updated with obs = 0.
    rays_clipped : int
        Rays (or foot contacts) with any part outside the window; a ray entirely outside
        updates nothing, a hit outside the window gives no hit.
    """

    cells_updated: int
    hits: int
    free: int
    rays_clipped: int


# ---------------------------------------------------------------- numba kernels


def _code_digest(*modules: types.ModuleType) -> int:
    """Return a 60-bit digest of the bytecode of every numba function defined in `modules`."""
    h = hashlib.sha256()

    def feed(code: types.CodeType) -> None:
        h.update(code.co_code)
        h.update(repr(code.co_names).encode())
        for const in code.co_consts:
            if isinstance(const, types.CodeType):
                feed(const)
            else:
                h.update(repr(const).encode())

    for mod in modules:
        for name in sorted(vars(mod)):
            py_func = getattr(getattr(mod, name), "py_func", None)
            if py_func is not None and py_func.__module__ == mod.__name__:
                h.update(name.encode())
                feed(py_func.__code__)
    return int(h.hexdigest()[:15], 16)


@numba.njit(inline="always")
def _product(cell):  # type: ignore[no-untyped-def]
    """Return occ * cred of a cell record in float64 (the neighbour term of eq. 3)."""
    return np.float64(cell.occ) * np.float64(cell.cred)


@numba.njit  # not cached itself: only inlined into the cached kernels below
def _apply(gain_args, cells, mark, geom, touched, n, kind, t_ns, motion,  # type: ignore[no-untyped-def]
           new_occ, new_cred):
    """Compute the batch's new cell values from the pre-batch grid, then write them.

    Returns (hits, free, new_occ, new_cred); the scratch arrays may have been regrown.
    """
    nx, ny, nz = geom[3], geom[4], geom[5]
    sxs = ny * nz
    wx, wy, wz = (nx - 1) * sxs, (ny - 1) * nz, nz - 1  # flat jumps of a wrap-around
    if new_occ.shape[0] < n:
        new_occ = _grow(new_occ, n)
        new_cred = _grow(new_cred, n)
    hits = 0
    bit = np.int64(1) << kind
    # The gains of the previous cell: consecutive cells of a ray through space never seen, or
    # seen by the same earlier scans, often have exactly the same inputs (bit for bit), and the
    # table lookup costs more than the comparison.
    last_neigh, last_count, last_age, last_ns = -1.0, np.int64(-1), -1.0, np.int64(-1)
    last_kc, last_ki = 0.0, 0.0
    for j in range(n):
        e = touched[j]
        f = e & _FLAT_MASK
        code = e >> _CODE_SHIFT
        obs = 1.0 if mark[f] & 2 else 0.0
        # Eq. 3 over the face neighbours inside the window (|N| counts only those), d = 1.
        if code == 63:
            # All six inside and none across the ring's seam: the common case, branch-free
            # (same terms in the same order as below, so the same bits).
            acc = (abs(obs - _product(cells[f - sxs])) + abs(obs - _product(cells[f + sxs]))
                   + abs(obs - _product(cells[f - nz])) + abs(obs - _product(cells[f + nz]))
                   + abs(obs - _product(cells[f - 1])) + abs(obs - _product(cells[f + 1])))
            nn = 6
        else:
            acc = 0.0
            nn = 0
            if code & 1:
                acc += abs(obs - _product(cells[f + wx if code & 64 else f - sxs]))
                nn += 1
            if code & 2:
                acc += abs(obs - _product(cells[f - wx if code & 128 else f + sxs]))
                nn += 1
            if code & 4:
                acc += abs(obs - _product(cells[f + wy if code & 256 else f - nz]))
                nn += 1
            if code & 8:
                acc += abs(obs - _product(cells[f - wy if code & 512 else f + nz]))
                nn += 1
            if code & 16:
                acc += abs(obs - _product(cells[f + wz if code & 1024 else f - 1]))
                nn += 1
            if code & 32:
                acc += abs(obs - _product(cells[f - wz if code & 2048 else f + 1]))
                nn += 1
        neigh = acc / nn if nn > 0 else 0.0
        c = cells[f]
        count = np.int64(c.count)
        if count == 0:
            age_ms = AGE_NEVER_MS
        else:
            dt = t_ns - c.t_last_ns
            age_ms = dt / 1.0e6 if dt > 0 else 0.0
        m = np.int64(c.sensor_mask)
        n_sensors = (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1) + ((m >> 3) & 1)
        if (neigh == last_neigh and count == last_count and age_ms == last_age
                and n_sensors == last_ns):
            k_cred, k_in = last_kc, last_ki
        else:
            k_cred, k_in = k_gains(gain_args, kind, motion, neigh, count, age_ms, n_sensors)
            # The table interpolates; keep a hair of overshoot from leaving [0, 1].
            k_cred = min(max(k_cred, 0.0), 1.0)
            k_in = min(max(k_in, 0.0), 1.0)
            last_neigh, last_count, last_age, last_ns = neigh, count, age_ms, n_sensors
            last_kc, last_ki = k_cred, k_in
        new_occ[j] = (1.0 - k_in) * np.float64(c.occ) + k_in * obs
        new_cred[j] = (1.0 - k_in) * np.float64(c.cred) + k_in * k_cred
        if obs == 1.0:
            hits += 1
        # Eq. 3 of the other cells reads only occ and cred, so the meta and the mark can be
        # written at once; occ and cred wait for the second pass.
        if count < 65535:
            c.count = count + 1
        c.t_last_ns = t_ns
        c.sensor_mask = m | bit
        mark[f] = 0
    for j in range(n):
        c = cells[touched[j] & _FLAT_MASK]
        c.occ = new_occ[j]
        c.cred = new_cred[j]
    return hits, n - hits, new_occ, new_cred


def _make_kernels(callee_digest: int) -> Any:
    """Return the cached batch kernel, keyed on the code of the modules they call.

    numba keys a cache entry on the source of the cached function's own file only, and a cached
    entry holds the machine code of everything it calls; kernels that inline ``fuzzy.k_gains``
    and the raycast gather would silently keep stale code after an edit there (and crash on a
    changed table layout). The digest of those modules' bytecode is a closure variable, which
    numba hashes into the cache key. (``_apply`` is therefore not cached on its own.) The closure
    must hold nothing but the int: a captured dispatcher would not pickle stably.
    """

    @numba.njit(cache=True)
    def many(gain_args, cells, mark, geom, res, is_foot, start, stop, origins,  # type: ignore[no-untyped-def]
             ends, soles, foot_height_m, kinds, t_ns, motion, touched, new_occ, new_cred,
             stats):
        # Integrate a sequence of batches in order, exactly as one call per batch would.
        for i in range(is_foot.shape[0]):
            if is_foot[i]:
                n, n_clipped, touched = _gather_foot(mark, geom, res, soles[i],
                                                     foot_height_m[i], touched, 0)
            else:
                n, n_clipped, touched = _gather_rays(mark, geom, res, origins[start[i]:stop[i]],
                                                     ends[start[i]:stop[i]], touched, 0)
            hits, free, new_occ, new_cred = _apply(gain_args, cells, mark, geom, touched, n,
                                                   kinds[i], t_ns[i], motion[i], new_occ,
                                                   new_cred)
            stats[i, 0] = hits
            stats[i, 1] = free
            stats[i, 2] = n_clipped
        return 0 * callee_digest, touched, new_occ, new_cred

    return many


_many_kernel = _make_kernels(_code_digest(fuzzy, raycast))


# ---------------------------------------------------------------- validating wrappers


def _check_common(kind: int, t_ns: int, motion: float) -> tuple[int, int, float]:
    if isinstance(kind, bool) or not isinstance(kind, (int, np.integer)):
        raise TypeError(f"kind must be an int sensor kind, got {type(kind).__name__}")
    if not 0 <= int(kind) < N_SENSOR_KINDS:
        raise ValueError(f"kind must be in [0, {N_SENSOR_KINDS}), got {kind}")
    if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
        raise TypeError(f"t_ns must be an int (nanoseconds), got {type(t_ns).__name__}")
    motion_f = float(motion)
    if not 0.0 <= motion_f <= 1.0:
        raise ValueError(f"motion must be in [0, 1] (speed / max speed), got {motion!r}")
    return int(kind), int(t_ns), motion_f


def _geometry(bmap: BaseMap) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    geom = np.array([*bmap.origin_index, *bmap.shape], dtype=np.int64)
    res = np.array(bmap.resolution_m, dtype=np.float64)
    return geom, res


def integrate_rays(bmap: BaseMap, origins_m: npt.ArrayLike, ends_m: npt.ArrayLike, *,
                   kind: int, t_ns: int, motion: float) -> BatchStats:
    """Return the statistics of integrating one batch of hit rays into `bmap` (in place).

    Parameters
    ----------
    bmap : BaseMap
        The base map; its cells are updated in place with its gain table.
    origins_m, ends_m : array_like, shape (N, 3), float
        Sensor origin and hit point of each ray, metres, world frame ``odom``. Every ray ends in a
        hit (drop out-of-range readings before). Parts outside the window are ignored.
    kind : int
        Sensor kind of the whole batch (``aigtool.grid.fuzzy.SENSOR_*``).
    t_ns : int
        Time of the batch, int64 nanoseconds.
    motion : float
        Motion status in [0, 1]: body speed / maximum speed, 0 = at rest.

    Returns
    -------
    BatchStats
        Distinct cells updated, hit cells, free cells, rays clipped by the window.

    Raises
    ------
    ValueError, TypeError
        On arrays of the wrong shape, non-finite coordinates or out-of-range arguments.
    """
    kind_i, t_i, motion_f = _check_common(kind, t_ns, motion)
    origins = np.ascontiguousarray(origins_m, dtype=np.float64)
    ends = np.ascontiguousarray(ends_m, dtype=np.float64)
    if origins.ndim == 1 and origins.shape == (3,):
        origins = np.broadcast_to(origins, ends.shape).copy() if ends.ndim == 2 else origins
    if origins.ndim != 2 or origins.shape[1:] != (3,) or ends.shape != origins.shape:
        raise ValueError(f"origins_m and ends_m must both have shape (N, 3), got "
                         f"{origins.shape} and {ends.shape}")
    if not (np.isfinite(origins).all() and np.isfinite(ends).all()):
        raise ValueError("origins_m and ends_m must be finite")
    if origins.size and max(np.abs(origins).max(), np.abs(ends).max()) > MAX_COORD_M:
        raise ValueError(f"origins_m and ends_m must lie within +-{MAX_COORD_M:g} m")
    return _one_batch(bmap, False, origins, ends, np.zeros(3), 0.0, kind_i, t_i, motion_f)


def integrate_foot(bmap: BaseMap, sole_m: npt.ArrayLike, foot_height_m: float, *, t_ns: int,
                   motion: float, kind: int = SENSOR_FOOT) -> BatchStats:
    """Return the statistics of integrating one foot contact into `bmap` (in place).

    The cell holding the sole gets obs = 1; the cells directly above it whose lower boundary lies
    below ``sole_z + foot_height_m`` (cell indices ``gz_sole + 1 .. floor((sole_z +
    foot_height_m) / res_z)``) get obs = 0, since the foot itself fills them.

    Parameters
    ----------
    bmap : BaseMap
        The base map, updated in place.
    sole_m : array_like, shape (3,)
        Sole position of the foot in stance, metres, world frame ``odom``.
    foot_height_m : float
        Height of the foot above its sole, metres (``config.sensors.foot.foot_height_m``), >= 0.
    t_ns, motion, kind
        As in :func:`integrate_rays`; `kind` defaults to the foot sensor.

    Returns
    -------
    BatchStats
        ``rays_clipped`` is 1 when the contact (or part of the foot) lies outside the window.
    """
    kind_i, t_i, motion_f = _check_common(kind, t_ns, motion)
    sole = np.ascontiguousarray(sole_m, dtype=np.float64)
    if sole.shape != (3,) or not np.isfinite(sole).all() or np.abs(sole).max() > MAX_COORD_M:
        raise ValueError(f"sole_m must be 3 finite coordinates within +-{MAX_COORD_M:g} m, got "
                         f"{sole_m!r}")
    h = float(foot_height_m)
    if not (math.isfinite(h) and 0.0 <= h <= MAX_COORD_M):
        raise ValueError(f"foot_height_m must be finite and >= 0, got {foot_height_m!r}")
    return _one_batch(bmap, True, np.zeros((0, 3)), np.zeros((0, 3)), sole, h, kind_i, t_i,
                      motion_f)


def _one_batch(bmap: BaseMap, is_foot: bool, origins: npt.NDArray[np.float64],
               ends: npt.NDArray[np.float64], sole: npt.NDArray[np.float64], foot_height_m: float,
               kind: int, t_ns: int, motion: float) -> BatchStats:
    """Return the statistics of one validated batch (a batch sequence of length one)."""
    hits, free, clipped = (int(v) for v in integrate_batches(
        bmap, is_foot=[is_foot], ray_start=[0], ray_stop=[len(ends)], origins_m=origins,
        ends_m=ends, soles_m=sole.reshape(1, 3), foot_height_m=[foot_height_m], kinds=[kind],
        t_ns=[t_ns], motion=[motion])[0])
    return BatchStats(hits + free, hits, free, clipped)


def integrate_batches(bmap: BaseMap, *, is_foot: npt.ArrayLike, ray_start: npt.ArrayLike,
                      ray_stop: npt.ArrayLike, origins_m: npt.ArrayLike, ends_m: npt.ArrayLike,
                      soles_m: npt.ArrayLike, foot_height_m: npt.ArrayLike, kinds: npt.ArrayLike,
                      t_ns: npt.ArrayLike, motion: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Return (B, 3) hits, free cells and clipped rays of B batches integrated in order.

    The same result as calling :func:`integrate_rays` and :func:`integrate_foot` once per batch,
    in one compiled loop (a walk log has hundreds of thousands of small batches).

    Parameters
    ----------
    bmap : BaseMap
        Updated in place.
    is_foot : array_like of bool, shape (B,)
        True for a foot contact, False for a ray batch.
    ray_start, ray_stop : array_like of int, shape (B,)
        A ray batch's rays are ``origins_m[ray_start:ray_stop]``; ignored for foot contacts.
    origins_m, ends_m : array_like, shape (R, 3)
        All rays of all ray batches, world frame, metres; every ray ends in a hit.
    soles_m : array_like, shape (B, 3)
        Sole position of each foot contact (ignored for ray batches).
    foot_height_m : array_like, shape (B,)
        Foot height of each foot contact (ignored for ray batches).
    kinds, t_ns, motion : array_like, shape (B,)
        Sensor kind, time (int64 ns) and motion status in [0, 1] of each batch.
    """
    foot = np.ascontiguousarray(is_foot, dtype=np.bool_)
    b = foot.shape[0]
    start = np.ascontiguousarray(ray_start, dtype=np.int64)
    stop = np.ascontiguousarray(ray_stop, dtype=np.int64)
    origins = np.ascontiguousarray(origins_m, dtype=np.float64).reshape(-1, 3)
    ends = np.ascontiguousarray(ends_m, dtype=np.float64).reshape(-1, 3)
    soles = np.ascontiguousarray(soles_m, dtype=np.float64).reshape(-1, 3)
    heights = np.ascontiguousarray(foot_height_m, dtype=np.float64)
    kind_a = np.ascontiguousarray(kinds, dtype=np.int64)
    t_a = np.ascontiguousarray(t_ns, dtype=np.int64)
    motion_a = np.ascontiguousarray(motion, dtype=np.float64)
    for name, arr in (("ray_start", start), ("ray_stop", stop), ("foot_height_m", heights),
                      ("kinds", kind_a), ("t_ns", t_a), ("motion", motion_a)):
        if arr.shape != (b,):
            raise ValueError(f"{name} must have shape ({b},) like is_foot, got {arr.shape}")
    if soles.shape != (b, 3):
        raise ValueError(f"soles_m must have shape ({b}, 3), got {soles.shape}")
    if origins.shape != ends.shape:
        raise ValueError(f"origins_m and ends_m differ in shape: {origins.shape}, {ends.shape}")
    rays = ~foot
    if rays.any() and (start[rays].min() < 0 or stop[rays].max() > len(origins)
                       or (stop[rays] < start[rays]).any()):
        raise ValueError("ray_start/ray_stop must index origins_m")
    if b and (kind_a.min() < 0 or kind_a.max() >= N_SENSOR_KINDS):
        raise ValueError(f"kinds must be in [0, {N_SENSOR_KINDS})")
    if b and not ((motion_a >= 0.0).all() and (motion_a <= 1.0).all()):
        raise ValueError("motion must be in [0, 1] (speed / max speed)")
    if not (np.isfinite(origins).all() and np.isfinite(ends).all()
            and np.isfinite(soles[foot]).all() and np.isfinite(heights[foot]).all()
            and (heights[foot] >= 0).all()):
        raise ValueError("ray ends, soles and foot heights must be finite (heights >= 0)")
    for arr in (origins, ends, soles[foot]):
        if arr.size and np.abs(arr).max() > MAX_COORD_M:
            raise ValueError(f"ray ends and soles must lie within +-{MAX_COORD_M:g} m")
    stats = np.zeros((b, 3), dtype=np.int64)
    if b == 0:
        return stats
    geom, res = _geometry(bmap)
    _, touched, new_occ, new_cred = _many_kernel(
        bmap.gains.kernel_args, *bmap._flat_cells(), geom, res, foot, start, stop, origins,
        ends, soles, heights, kind_a, t_a, motion_a, bmap._touched, bmap._new_occ,
        bmap._new_cred, stats)
    bmap._keep_scratch(touched, new_occ, new_cred)
    return stats
