"""The paper's cell update (eq. 1-3 with fuzzy gains) as the cell-update model ``"aig"``.

:class:`Integrator` implements :class:`~aigtool.grid.model.CellModel`: it holds the compiled
gain table and the scratch buffers of the kernel, and integrates :class:`~.batches.Batches` into
the cells of a window that it is handed (it owns nothing of the map). One batch = one sensor
message (docs/grid.md, "Measurement batches"). The kernel works in phases so that a batch is
order-independent inside itself:

1. **gather** (:mod:`aigtool.grid.raycast`): walk every ray with an exact 3D DDA (Amanatides and
   Woo) over the anisotropic grid, clipped to the window, and record each touched cell once in
   a list; a per-cell mark byte holds its observation (1 = free, 3 = hit), so a hit wins over a
   pass-through whatever the ray order;
2. **compute**: for every listed cell, from the occ and cred of the grid before the batch, the
   neighbourhood term of eq. 3 (:func:`eq3_neighbourhood`) over the six face neighbours inside
   the window, the meta inputs, the fuzzy gains (:func:`aigtool.grid.fuzzy.k_gains`) and the
   new occ, cred of eq. 1-2 (:func:`eq1_2_update`; float64 arithmetic, stored float32); the
   meta (count + 1 saturating, t_last = t_ns, mask |= 1 << kind) and the mark byte are written
   right away, as no other cell's update reads them;
3. **write**: the new occ and cred.

:mod:`aigtool.grid.reference` computes the same update cell by cell in plain Python; the tests
compare the two. The thin functions :func:`integrate_rays`, :func:`integrate_foot` and
:func:`integrate_batches` validate their arguments into :class:`~.batches.Batches` and hand them
to any cell-update model.

The kernels call :func:`aigtool.grid.fuzzy.k_gains_batch` directly (a gain function passed as a
value would make numba refuse to cache them); everything the gains depend on comes in through
``GainTable.kernel_args``. Their numba cache entries carry a digest of the code of the modules
they inline (the fuzzy kernel, ``raycast``), so editing those recompiles them
(:func:`_make_kernels`).
"""

from __future__ import annotations

import hashlib
import types
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid import blocks, raycast
from aigtool.grid.batches import Batches, BatchStats
from aigtool.grid.cells import SENSOR_FOOT, Window
from aigtool.grid.fuzzy import kernel as fuzzy_kernel
from aigtool.grid.fuzzy.kernel import gains_prep, k_gains_batch
from aigtool.grid.raycast import CODE_SHIFT, FLAT_MASK, gather_foot, gather_rays, grow

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.blocks import BlockStore
    from aigtool.grid.fuzzy.table import GainTable
    from aigtool.grid.model import CellModel

__all__ = ["AGE_NEVER_MS", "BatchStats", "Integrator", "eq1_2_update", "eq3_neighbourhood",
           "integrate_batches", "integrate_foot", "integrate_rays"]

AGE_NEVER_MS = 1.0e12
"""Age in ms passed to the gains for a cell that was never measured (the table clamps it)."""

# ---------------------------------------------------------------- numba kernels

# Global values a numba function reads are frozen into its machine code, so the digest below
# hashes them too.
_CONSTANT_TYPES = (bool, int, float, str, bytes, tuple, np.integer, np.floating)


def code_digest(*modules: types.ModuleType) -> int:
    """Return a 60-bit digest of the numba functions defined in `modules`.

    It hashes each function's bytecode and the values of the module-level constants it reads
    (numba freezes a global into the machine code, so a changed constant is changed code).
    """
    h = hashlib.sha256()

    def feed(code: types.CodeType, scope: dict[str, Any]) -> None:
        h.update(code.co_code)
        h.update(repr(code.co_names).encode())
        for name in code.co_names:
            value = scope.get(name)
            if isinstance(value, _CONSTANT_TYPES):
                h.update(f"{name}={value!r}".encode())
        for const in code.co_consts:
            if isinstance(const, types.CodeType):
                feed(const, scope)
            else:
                h.update(repr(const).encode())

    for mod in modules:
        for name in sorted(vars(mod)):
            py_func = getattr(getattr(mod, name), "py_func", None)
            if py_func is not None and py_func.__module__ == mod.__name__:
                h.update(name.encode())
                feed(py_func.__code__, vars(mod))
    return int(h.hexdigest()[:15], 16)


@numba.njit(inline="always")
def _product(cell):  # type: ignore[no-untyped-def]
    """Return occ * cred of a cell record in float64 (the neighbour term of eq. 3)."""
    return np.float64(cell.occ) * np.float64(cell.cred)


@numba.njit(inline="always")
def eq3_neighbourhood(cells, links, f, code, obs, lbc, xs, ys, jx, jy, jz):  # type: ignore[no-untyped-def]
    """Return eq. 3, ``n = sum_D |obs - occ(D) cred(D)| / |N|``, of the cell at pool index `f`.

    D runs over the six face neighbours inside the window (``|N|`` counts only those; 0 when
    there is none), d = 1. `code` is the touched-list neighbour code of the cell
    (:mod:`aigtool.grid.raycast`): bits 0-5 say which neighbour (-x, +x, -y, +y, -z, +z) lies
    inside the window, bits 6-11 whether it lies across a face of the cell's block (then in the
    block that the block's `links` row names: block 0, all fresh, when never touched). `lbc` is
    log2 of the cells per block, `xs`, `ys` the x and y strides inside a block and `jx`, `jy`,
    `jz` the jumps from one face of a block to the opposite one (aigtool.grid.blocks).
    """
    if code == 63:
        # All six inside and in the same block: the common case, branch-free (same terms in
        # the same order as below, so the same bits).
        acc = (abs(obs - _product(cells[f - xs])) + abs(obs - _product(cells[f + xs]))
               + abs(obs - _product(cells[f - ys])) + abs(obs - _product(cells[f + ys]))
               + abs(obs - _product(cells[f - 1])) + abs(obs - _product(cells[f + 1])))
        nn = 6
    else:
        p = f >> lbc
        fin = f - (p << lbc)
        acc = 0.0
        nn = 0
        if code & 1:
            g = (np.int64(links[p, 0]) << lbc) + fin + jx if code & 64 else f - xs
            acc += abs(obs - _product(cells[g]))
            nn += 1
        if code & 2:
            g = (np.int64(links[p, 1]) << lbc) + fin - jx if code & 128 else f + xs
            acc += abs(obs - _product(cells[g]))
            nn += 1
        if code & 4:
            g = (np.int64(links[p, 2]) << lbc) + fin + jy if code & 256 else f - ys
            acc += abs(obs - _product(cells[g]))
            nn += 1
        if code & 8:
            g = (np.int64(links[p, 3]) << lbc) + fin - jy if code & 512 else f + ys
            acc += abs(obs - _product(cells[g]))
            nn += 1
        if code & 16:
            g = (np.int64(links[p, 4]) << lbc) + fin + jz if code & 1024 else f - 1
            acc += abs(obs - _product(cells[g]))
            nn += 1
        if code & 32:
            g = (np.int64(links[p, 5]) << lbc) + fin - jz if code & 2048 else f + 1
            acc += abs(obs - _product(cells[g]))
            nn += 1
    return acc / nn if nn > 0 else 0.0


@numba.njit(inline="always")
def eq1_2_update(occ, cred, obs, k_cred, k_in):  # type: ignore[no-untyped-def]
    """Return eq. 1-2, ``((1 - k_in) occ + k_in obs, (1 - k_in) cred + k_in k_cred)``, float64."""
    return (1.0 - k_in) * occ + k_in * obs, (1.0 - k_in) * cred + k_in * k_cred


@numba.njit  # not cached itself: only compiled into the cached kernels below
def _apply(gain_args, st, touched, n, kind, t_ns, motion, new_occ,  # type: ignore[no-untyped-def]
           new_cred):
    """Compute the batch's new cell values from the pre-batch grid, then write them.

    Returns (hits, free, new_occ, new_cred); the scratch arrays may have been regrown.
    """
    cells, mark, _, links, _, _, bgeom = st
    ly, lz = bgeom[1], bgeom[2]
    lbc = bgeom[0] + ly + lz
    xs, ys = np.int64(1) << (ly + lz), np.int64(1) << lz  # strides inside a block
    # jumps from one face of a block to the opposite one
    jx, jy, jz = ((np.int64(1) << bgeom[0]) - 1) * xs, ((np.int64(1) << ly) - 1) * ys, ys - 1
    if new_occ.shape[0] < n:
        new_occ = grow(new_occ, n)
        new_cred = grow(new_cred, n)
    hits = 0
    bit = np.int64(1) << kind
    # The gains of the previous cell: consecutive cells of a ray through space never seen, or
    # seen by the same earlier scans, often have exactly the same inputs (bit for bit), and the
    # table lookup costs more than the comparison.
    last_neigh, last_count, last_age, last_ns = -1.0, np.int64(-1), -1.0, np.int64(-1)
    last_kc, last_ki = 0.0, 0.0
    # The gains' constants of the batch's kind and motion, once (k_gains_batch returns the
    # bits of k_gains; about 0.2 us, less than the gather's own set-up of a batch).
    prep = gains_prep(gain_args, kind, motion)
    for j in range(n):
        e = touched[j]
        f = e & FLAT_MASK
        obs = 1.0 if mark[f] & 2 else 0.0
        neigh = eq3_neighbourhood(cells, links, f, e >> CODE_SHIFT, obs, lbc, xs, ys, jx, jy, jz)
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
            k_cred, k_in = k_gains_batch(gain_args, prep, kind, motion, neigh, count, age_ms,
                                         n_sensors)
            # The table interpolates; keep a hair of overshoot from leaving [0, 1].
            k_cred = min(max(k_cred, 0.0), 1.0)
            k_in = min(max(k_in, 0.0), 1.0)
            last_neigh, last_count, last_age, last_ns = neigh, count, age_ms, n_sensors
            last_kc, last_ki = k_cred, k_in
        new_occ[j], new_cred[j] = eq1_2_update(np.float64(c.occ), np.float64(c.cred), obs,
                                               k_cred, k_in)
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
        c = cells[touched[j] & FLAT_MASK]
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

    @numba.njit(cache=True, nogil=True)
    def many(gain_args, st, geom, res, is_foot, start, stop, origins,  # type: ignore[no-untyped-def]
             ends, soles, foot_height_m, kinds, t_ns, motion, touched, new_occ, new_cred,
             stats):
        # Integrate a sequence of batches in order, exactly as one call per batch would.
        for i in range(is_foot.shape[0]):
            if is_foot[i]:
                n, n_clipped, touched = gather_foot(st, geom, res, soles[i],
                                                     foot_height_m[i], touched, 0)
            else:
                n, n_clipped, touched = gather_rays(st, geom, res, origins[start[i]:stop[i]],
                                                     ends[start[i]:stop[i]], touched, 0)
            hits, free, new_occ, new_cred = _apply(gain_args, st, touched, n, kinds[i],
                                                   t_ns[i], motion[i], new_occ, new_cred)
            stats[i, 0] = hits
            stats[i, 1] = free
            stats[i, 2] = n_clipped
        return 0 * callee_digest, touched, new_occ, new_cred

    return many


_many_kernel = _make_kernels(code_digest(fuzzy_kernel, raycast, blocks))


# ---------------------------------------------------------------- the model


class Integrator:
    """The paper's cell-update model (``"aig"``): eq. 1-3 with the fuzzy gains of a rule set.

    Implements :class:`~aigtool.grid.model.CellModel`. It holds the gain table and the kernel's
    scratch: the list of touched cells and the new values of a batch (these grow with the
    largest batch seen and are reused; the mark bytes live with the cells, in the map's
    :class:`~aigtool.grid.blocks.BlockStore`). One Integrator may serve several maps, one call
    at a time.

    Parameters
    ----------
    gains : GainTable
        Compiled fuzzy gains (``aigtool.rules.gain_table`` or
        ``aigtool.grid.fuzzy.compile_gain_table``); its ``kernel_args`` go to ``k_gains`` for
        every updated cell.

    Examples
    --------
    >>> from aigtool.config import Config
    >>> from aigtool.grid.basemap import BaseMap
    >>> from aigtool.rules import gain_table, load_rules
    >>> model = Integrator(gain_table(load_rules(None), [0.8, 0.5, 0.95, 0.7]))
    >>> bmap = BaseMap(Config().grid)
    >>> st = integrate_rays(bmap, model, [[0.0, 0.0, 0.3]], [[0.5, 0.0, -0.1]], kind=0,
    ...                     t_ns=1, motion=0.0)
    >>> st.hits, st.cells_updated > 1
    (1, True)
    """

    name = "aig"

    def __init__(self, gains: GainTable) -> None:
        self.gains = gains
        self._touched = np.empty(4096, dtype=np.int64)
        self._new_occ = np.empty(4096, dtype=np.float32)
        self._new_cred = np.empty(4096, dtype=np.float32)

    def params(self) -> dict[str, Any]:
        """Return the JSON-able parameters: the rules' SHA-256 and the sensor qualities."""
        return {"rules_sha256": self.gains.rules_sha256,
                "qualities": [float(q) for q in self.gains.qualities]}

    def integrate(self, blocks: BlockStore, window: Window, batches: Batches
                  ) -> npt.NDArray[np.int64]:
        """Return (B, 3) int64 hits, free cells and clipped rays of `batches`, applied in order.

        The cells of `blocks` (the map's :class:`~aigtool.grid.blocks.BlockStore`, of
        ``window.shape``) are updated in place.
        """
        blocks.check(window)
        stats = np.zeros((len(batches), 3), dtype=np.int64)
        if len(batches) == 0:
            return stats
        b = batches
        _, self._touched, self._new_occ, self._new_cred = _many_kernel(
            self.gains.kernel_args, blocks.args(), window.geom(), window.res(),
            b.is_foot, b.ray_start, b.ray_stop, b.origins_m, b.ends_m, b.soles_m,
            b.foot_height_m, b.kinds, b.t_ns, b.motion, self._touched, self._new_occ,
            self._new_cred, stats)
        return stats


# ---------------------------------------------------------------- thin functions


def _one(bmap: BaseMap, model: CellModel, batches: Batches) -> BatchStats:
    hits, free, clipped = (int(v) for v in model.integrate(bmap.blocks, bmap.window, batches)[0])
    return BatchStats(hits + free, hits, free, clipped)


def integrate_rays(bmap: BaseMap, model: CellModel, origins_m: npt.ArrayLike,
                   ends_m: npt.ArrayLike, *, kind: int, t_ns: int, motion: float) -> BatchStats:
    """Return the statistics of integrating one batch of hit rays into `bmap` (in place).

    Parameters
    ----------
    bmap : BaseMap
        The base map; its cells are updated in place.
    model : CellModel
        The cell-update model, e.g. an :class:`Integrator`.
    origins_m, ends_m, kind, t_ns, motion
        The batch, as for :meth:`Batches.rays <aigtool.grid.batches.Batches.rays>`: sensor
        origin(s) and hit points (N, 3) in metres, world frame; sensor kind; time in ns;
        motion status in [0, 1]. Parts of rays outside the window are ignored.

    Returns
    -------
    BatchStats
        Distinct cells updated, hit cells, free cells, rays clipped by the window.

    Raises
    ------
    ValueError, TypeError
        On arrays of the wrong shape, non-finite coordinates or out-of-range arguments.
    """
    return _one(bmap, model, Batches.rays(origins_m, ends_m, kind=kind, t_ns=t_ns,
                                          motion=motion))


def integrate_foot(bmap: BaseMap, model: CellModel, sole_m: npt.ArrayLike, foot_height_m: float,
                   *, t_ns: int, motion: float, kind: int = SENSOR_FOOT) -> BatchStats:
    """Return the statistics of integrating one foot contact into `bmap` (in place).

    The sole's cell gets obs = 1 and the cells the foot fills above it obs = 0
    (:meth:`Batches.foot <aigtool.grid.batches.Batches.foot>`); ``rays_clipped`` is 1 when the
    contact (or part of the foot) lies outside the window.
    """
    return _one(bmap, model, Batches.foot(sole_m, foot_height_m, t_ns=t_ns, motion=motion,
                                          kind=kind))


def integrate_batches(bmap: BaseMap, model: CellModel, *, is_foot: npt.ArrayLike,
                      ray_start: npt.ArrayLike, ray_stop: npt.ArrayLike,
                      origins_m: npt.ArrayLike, ends_m: npt.ArrayLike, soles_m: npt.ArrayLike,
                      foot_height_m: npt.ArrayLike, kinds: npt.ArrayLike, t_ns: npt.ArrayLike,
                      motion: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Return (B, 3) hits, free cells and clipped rays of B batches integrated in order.

    The same result as calling :func:`integrate_rays` and :func:`integrate_foot` once per batch,
    in one compiled loop (a walk log has hundreds of thousands of small batches). The keyword
    arrays are those of :meth:`Batches.of <aigtool.grid.batches.Batches.of>`.
    """
    batches = Batches.of(is_foot=is_foot, ray_start=ray_start, ray_stop=ray_stop,
                         origins_m=origins_m, ends_m=ends_m, soles_m=soles_m,
                         foot_height_m=foot_height_m, kinds=kinds, t_ns=t_ns, motion=motion)
    return model.integrate(bmap.blocks, bmap.window, batches)
