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
   neighbourhood term of eq. 3 over the six face neighbours inside the window and the meta
   inputs (:func:`_inputs`), the fuzzy gains (:func:`aigtool.grid.fuzzy.k_gains_many`, the bits
   of :func:`~aigtool.grid.fuzzy.k_gains`) and the new occ, cred of eq. 1-2
   (:func:`eq1_2_update`; float64 arithmetic, stored float32); the meta (count + 1 saturating,
   t_last = t_ns, mask |= 1 << kind) and the mark byte are written right away, as no other
   cell's update reads them. Disjoint ranges of the list may be computed on different threads
   (:class:`Integrator`, ``threads``);
3. **write**: the new occ and cred.

:mod:`aigtool.grid.reference` computes the same update cell by cell in plain Python; the tests
compare the two. The thin functions :func:`integrate_rays`, :func:`integrate_foot` and
:func:`integrate_batches` validate their arguments into :class:`~.batches.Batches` and hand them
to any cell-update model.

The kernels call :func:`aigtool.grid.fuzzy.k_gains_many` directly (a gain function passed as a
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
from aigtool.grid.blocks import TIMES, register_time, time_index
from aigtool.grid.cells import SENSOR_FOOT, Window
from aigtool.grid.fuzzy import kernel as fuzzy_kernel
from aigtool.grid.fuzzy.kernel import gains_prep, k_gains_many
from aigtool.grid.raycast import CODE_SHIFT, FLAT_MASK, gather_foot, gather_rays, grow
from aigtool.grid.threads import THREADS_ENV, grid_threads, pool

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.blocks import BlockStore
    from aigtool.grid.fuzzy.table import GainTable
    from aigtool.grid.model import CellModel

__all__ = ["AGE_NEVER_MS", "PARALLEL_MIN_CELLS", "PARALLEL_MIN_RAYS", "THREADS_ENV", "BatchStats",
           "Integrator", "eq1_2_update", "grid_threads", "integrate_batches", "integrate_foot",
           "integrate_rays"]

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
def _term(obs, cell):  # type: ignore[no-untyped-def]
    """Return ``|obs - occ cred|`` of a neighbour's record in float64 (one term of eq. 3)."""
    return abs(obs - np.float64(cell.occ) * np.float64(cell.cred))


@numba.njit(inline="always")
def eq1_2_update(occ, cred, obs, k_cred, k_in):  # type: ignore[no-untyped-def]
    """Return eq. 1-2, ``((1 - k_in) occ + k_in obs, (1 - k_in) cred + k_in k_cred)``, float64."""
    return (1.0 - k_in) * occ + k_in * obs, (1.0 - k_in) * cred + k_in * k_cred


# The compute phase of a batch runs in three loops over the touched list: `_inputs` reads what
# the gains need (eq. 3 and the meta) into the scratch `sc`, SC float64 slots per cell, and
# writes the meta; `fuzzy.k_gains_many` turns them into gains; `_update` into the new occ and
# cred. Each takes the arrays once per call and hands its inlined helpers records and scalars
# only: an array handed to an inlined helper costs an atomic reference-count increment and decrement
# per call, which numba's pruning pass does not remove inside a branching loop
# (docs/performance.md, "Grid insertion vs OctoMap").
SC = 8
SC_NEIGH, SC_COUNT, SC_AGE, SC_SENSORS, SC_OCC, SC_CRED, SC_OBS = 0, 1, 2, 3, 4, 5, 6
SC_KCRED, SC_KIN = 0, 1  # where k_gains_many leaves the gains (over the first two inputs)


@numba.njit(nogil=True)
def _inputs(st, touched, j0, j1, kind, t_ns, sc):  # type: ignore[no-untyped-def]
    """Fill `sc` for the cells ``touched[j0:j1]`` and write their meta; return the hit count.

    Per cell: eq. 3, ``n = sum_D |obs - occ(D) cred(D)| / |N|`` over the six face neighbours
    inside the window (``|N|`` counts only those; 0 when there is none), d = 1, from the grid
    before the batch; the count, age and sensor count the gains read; the cell's occ, cred and
    obs. The touched-list code of a cell (:mod:`aigtool.grid.raycast`) says which neighbour
    (-x, +x, -y, +y, -z, +z, bits 0-5) lies inside the window and which (bits 6-11) across a
    face of the cell's block, in the block its link row names (block 0, all fresh, when never
    touched). The meta (count + 1 saturating, t_last = t_ns, mask |= 1 << kind) and the mark
    byte are written at once: no other cell's eq. 3 reads them.
    """
    cells, mark, _, links, _, state, bgeom = st
    ti = time_index(cells, state, bgeom, t_ns)  # the batch time's index in the store's table
    ly, lz = bgeom[1], bgeom[2]
    lbc = bgeom[0] + ly + lz
    xs, ys = np.int64(1) << (ly + lz), np.int64(1) << lz  # strides inside a block
    # jumps from one face of a block to the opposite one
    jx, jy, jz = ((np.int64(1) << bgeom[0]) - 1) * xs, ((np.int64(1) << ly) - 1) * ys, ys - 1
    bit = np.int64(1) << kind
    hits = 0
    for j in range(j0, j1):
        e = touched[j]
        f = e & FLAT_MASK
        code = e >> CODE_SHIFT
        obs = 1.0 if mark[f] & 2 else 0.0
        if code == 63:
            # All six inside and in the same block: the common case (same terms in the same
            # order as below, so the same bits).
            acc = (_term(obs, cells[f - xs]) + _term(obs, cells[f + xs])
                   + _term(obs, cells[f - ys]) + _term(obs, cells[f + ys])
                   + _term(obs, cells[f - 1]) + _term(obs, cells[f + 1]))
            nn = 6
        else:
            p = f >> lbc
            fin = f - (p << lbc)
            acc = 0.0
            nn = 0
            if code & 1:
                g = (np.int64(links[p, 0]) << lbc) + fin + jx if code & 64 else f - xs
                acc += _term(obs, cells[g])
                nn += 1
            if code & 2:
                g = (np.int64(links[p, 1]) << lbc) + fin - jx if code & 128 else f + xs
                acc += _term(obs, cells[g])
                nn += 1
            if code & 4:
                g = (np.int64(links[p, 2]) << lbc) + fin + jy if code & 256 else f - ys
                acc += _term(obs, cells[g])
                nn += 1
            if code & 8:
                g = (np.int64(links[p, 3]) << lbc) + fin - jy if code & 512 else f + ys
                acc += _term(obs, cells[g])
                nn += 1
            if code & 16:
                g = (np.int64(links[p, 4]) << lbc) + fin + jz if code & 1024 else f - 1
                acc += _term(obs, cells[g])
                nn += 1
            if code & 32:
                g = (np.int64(links[p, 5]) << lbc) + fin - jz if code & 2048 else f + 1
                acc += _term(obs, cells[g])
                nn += 1
        c = cells[f]
        count = np.int64(c.count)
        if count == 0:
            age_ms = AGE_NEVER_MS
        else:
            dt = t_ns - state[TIMES + c.t_idx]
            age_ms = dt / 1.0e6 if dt > 0 else 0.0
        m = np.int64(c.sensor_mask)
        k = j * SC
        sc[k + SC_NEIGH] = acc / nn if nn > 0 else 0.0
        sc[k + SC_COUNT] = count
        sc[k + SC_AGE] = age_ms
        sc[k + SC_SENSORS] = (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1) + ((m >> 3) & 1)
        sc[k + SC_OCC] = c.occ
        sc[k + SC_CRED] = c.cred
        sc[k + SC_OBS] = obs
        if obs == 1.0:
            hits += 1
        if count < 65535:
            c.count = count + 1
        c.t_idx = ti
        c.sensor_mask = m | bit
        mark[f] = 0
    return hits


@numba.njit(nogil=True)
def _update(sc, j0, j1, new_occ, new_cred):  # type: ignore[no-untyped-def]
    """Write eq. 1-2's new occ and cred of the cells j0 .. j1 - 1 from their gains in `sc`."""
    for j in range(j0, j1):
        k = j * SC
        # The table interpolates; keep a hair of overshoot from leaving [0, 1].
        k_cred = min(max(sc[k + SC_KCRED], 0.0), 1.0)
        k_in = min(max(sc[k + SC_KIN], 0.0), 1.0)
        new_occ[j], new_cred[j] = eq1_2_update(sc[k + SC_OCC], sc[k + SC_CRED], sc[k + SC_OBS],
                                               k_cred, k_in)


@numba.njit(nogil=True)
def _compute(gain_args, st, touched, j0, j1, kind, t_ns, motion, sc,  # type: ignore[no-untyped-def]
             new_occ, new_cred):
    """Return the hits among the cells j0 .. j1 - 1 after computing their new occ and cred.

    The scratch arrays must hold the batch. Cells of disjoint ranges may be computed in any
    order and at the same time: they read only the pre-batch occ and cred of other cells.
    """
    hits = _inputs(st, touched, j0, j1, kind, t_ns, sc)
    # The gains' constants of the batch's kind and motion, once (about 0.2 us); k_gains_many
    # turns each cell's inputs into the bits of k_gains.
    k_gains_many(gain_args, gains_prep(gain_args, kind, motion), kind, motion, sc, SC, j0, j1)
    _update(sc, j0, j1, new_occ, new_cred)
    return hits


@numba.njit(nogil=True)
def _write(st, touched, n, new_occ, new_cred):  # type: ignore[no-untyped-def]
    """Write the new occ and cred of the batch's n cells (after every cell's eq. 3 read)."""
    cells = st[0]
    for j in range(n):
        c = cells[touched[j] & FLAT_MASK]
        c.occ = new_occ[j]
        c.cred = new_cred[j]


@numba.njit  # not cached itself: only compiled into the cached kernels below
def _apply(gain_args, st, touched, n, kind, t_ns, motion, new_occ,  # type: ignore[no-untyped-def]
           new_cred, sc):
    """Compute the batch's new cell values from the pre-batch grid, then write them.

    Returns (hits, free, new_occ, new_cred, sc); the scratch arrays may have been regrown.
    """
    if new_occ.shape[0] < n:
        new_occ = grow(new_occ, n)
        new_cred = grow(new_cred, n)
    sc = grow(sc, n * SC)
    hits = _compute(gain_args, st, touched, 0, n, kind, t_ns, motion, sc, new_occ, new_cred)
    _write(st, touched, n, new_occ, new_cred)
    return hits, n - hits, new_occ, new_cred, sc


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
             ends, soles, foot_height_m, kinds, t_ns, motion, touched, new_occ, new_cred, sc,
             stats):
        # Integrate a sequence of batches in order, exactly as one call per batch would.
        for i in range(is_foot.shape[0]):
            if is_foot[i]:
                n, n_clipped, touched = gather_foot(st, geom, res, soles[i],
                                                     foot_height_m[i], touched, 0)
            else:
                n, n_clipped, touched = gather_rays(st, geom, res, origins[start[i]:stop[i]],
                                                     ends[start[i]:stop[i]], touched, 0)
            hits, free, new_occ, new_cred, sc = _apply(gain_args, st, touched, n, kinds[i],
                                                       t_ns[i], motion[i], new_occ, new_cred, sc)
            stats[i, 0] = hits
            stats[i, 1] = free
            stats[i, 2] = n_clipped
        return 0 * callee_digest, touched, new_occ, new_cred, sc

    # One large ray batch in phases, for the threaded path of Integrator.integrate: the gather
    # (one thread: it allocates blocks and ORs the marks), the compute of disjoint ranges of
    # its cells (any thread), the write (after every range).
    @numba.njit(cache=True, nogil=True)
    def gather(st, geom, res, origins, ends, touched):  # type: ignore[no-untyped-def]
        n, n_clipped, touched = gather_rays(st, geom, res, origins, ends, touched, 0)
        return n + 0 * callee_digest, n_clipped, touched

    @numba.njit(cache=True, nogil=True)
    def compute(gain_args, st, touched, j0, j1, kind, t_ns,  # type: ignore[no-untyped-def]
                motion, sc, new_occ, new_cred):
        return _compute(gain_args, st, touched, j0, j1, kind, t_ns, motion, sc, new_occ,
                        new_cred) + 0 * callee_digest

    @numba.njit(cache=True, nogil=True)
    def write(st, touched, n, new_occ, new_cred):  # type: ignore[no-untyped-def]
        _write(st, touched, n, new_occ, new_cred)
        return 0 * callee_digest

    return many, gather, compute, write


_many_kernel, _gather_kernel, _compute_kernel, _write_kernel = _make_kernels(
    code_digest(fuzzy_kernel, raycast, blocks))

# ---------------------------------------------------------------- threads

PARALLEL_MIN_RAYS = 256
"""A ray batch with fewer rays stays in the one-call loop of small batches (the default)."""

PARALLEL_MIN_CELLS = 2048
"""A gathered batch with fewer cells is computed on one thread: the hand-off to a second thread
costs tens of microseconds, about what 500 cells of compute take."""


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

    def __init__(self, gains: GainTable, threads: int | None = None) -> None:
        self.gains = gains
        self.threads = grid_threads() if threads is None else grid_threads(str(threads))
        self._touched = np.empty(4096, dtype=np.int64)
        self._new_occ = np.empty(4096, dtype=np.float32)
        self._new_cred = np.empty(4096, dtype=np.float32)
        self._sc = np.empty(4096 * SC, dtype=np.float64)

    def params(self) -> dict[str, Any]:
        """Return the JSON-able parameters: the rules' SHA-256 and the sensor qualities."""
        return {"rules_sha256": self.gains.rules_sha256,
                "qualities": [float(q) for q in self.gains.qualities]}

    def integrate(self, blocks: BlockStore, window: Window, batches: Batches
                  ) -> npt.NDArray[np.int64]:
        """Return (B, 3) int64 hits, free cells and clipped rays of `batches`, applied in order.

        The cells of `blocks` (the map's :class:`~aigtool.grid.blocks.BlockStore`, of
        ``window.shape``) are updated in place. With more than one thread (``threads``), a ray
        batch of at least :data:`PARALLEL_MIN_RAYS` rays whose gather gives at least
        :data:`PARALLEL_MIN_CELLS` cells has its compute split over the threads; the bytes are
        the same (a batch is order-independent inside itself).
        """
        blocks.check(window)
        stats = np.zeros((len(batches), 3), dtype=np.int64)
        if len(batches) == 0:
            return stats
        st, geom, res = blocks.args(), window.geom(), window.res()
        big: list[int] = []
        if self.threads > 1:
            sizes = np.where(batches.is_foot, 0, batches.ray_stop - batches.ray_start)
            big = np.flatnonzero(sizes >= PARALLEL_MIN_RAYS).tolist()
        start = 0
        for i in [*big, len(batches)]:
            if i > start:
                self._many(st, geom, res, batches, start, i, stats)
            if i < len(batches):
                self._threaded(st, geom, res, batches, i, stats)
            start = i + 1
        return stats

    def _many(self, st: tuple[Any, ...], geom: Any, res: Any, b: Batches, i: int, j: int,
              stats: npt.NDArray[np.int64]) -> None:
        # Batches i .. j - 1 in one compiled loop (a walk log's many small batches).
        _, self._touched, self._new_occ, self._new_cred, self._sc = _many_kernel(
            self.gains.kernel_args, st, geom, res, b.is_foot[i:j], b.ray_start[i:j],
            b.ray_stop[i:j], b.origins_m, b.ends_m, b.soles_m[i:j], b.foot_height_m[i:j],
            b.kinds[i:j], b.t_ns[i:j], b.motion[i:j], self._touched, self._new_occ,
            self._new_cred, self._sc, stats[i:j])

    def _threaded(self, st: tuple[Any, ...], geom: Any, res: Any, b: Batches, i: int,
                  stats: npt.NDArray[np.int64]) -> None:
        # Ray batch i: the gather, then its cells' compute in `threads` disjoint ranges (this
        # thread takes the first), then the write.
        r0, r1 = int(b.ray_start[i]), int(b.ray_stop[i])
        n, clipped, self._touched = _gather_kernel(st, geom, res, b.origins_m[r0:r1],
                                                   b.ends_m[r0:r1], self._touched)
        register_time(st, int(b.t_ns[i]))  # here, so the threads only read the table of times
        if self._new_occ.shape[0] < n:
            self._new_occ = np.empty(2 * n, dtype=np.float32)
            self._new_cred = np.empty(2 * n, dtype=np.float32)
        if self._sc.shape[0] < n * SC:
            self._sc = np.empty(2 * n * SC, dtype=np.float64)
        args = (self.gains.kernel_args, st, self._touched)
        rest = (int(b.kinds[i]), int(b.t_ns[i]), float(b.motion[i]), self._sc, self._new_occ,
                self._new_cred)
        parts = min(self.threads, max(1, n // (PARALLEL_MIN_CELLS // 2)))
        cuts = [n * k // parts for k in range(parts + 1)]
        futures = [pool(parts - 1).submit(_compute_kernel, *args, cuts[k], cuts[k + 1], *rest)
                   for k in range(1, parts)]
        hits = _compute_kernel(*args, cuts[0], cuts[1], *rest)
        hits += sum(f.result() for f in futures)
        _write_kernel(st, self._touched, n, self._new_occ, self._new_cred)
        stats[i] = (hits, n - hits, clipped)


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
