"""Block-sparse storage of the base map's ring: blocks of cells allocated on first touch.

The window keeps its ring addressing (cell ``g`` in slot ``g mod n`` per axis, docs/grid.md);
the slots are grouped into blocks of ``bx x by x bz`` cells, each side the largest power of two
that divides the window's side, at most :data:`MAX_BLOCK` (the default window: 16 x 16 x 8
cells, 32 KiB), so the block of a slot and the place in it are shifts and masks and a block
never straddles the ring's seam. docs/storage.md gives the design and the figures:

* a **block table** (int32 per block of the ring) holds the pool index of each block, or 0 for
  a block never touched; pool block 0 is one shared fresh block, read, never written;
* the **pool** holds the cell records (:data:`~aigtool.grid.cells.CELL_DTYPE`, 15 B) and the
  cell models' mark byte of every allocated block, and per block its six face neighbours' pool
  indices (eq. 3 crosses a block face without a table lookup) and its own table index;
* a **table of batch times** (int64) that a cell's ``t_idx`` indexes: every batch appends its
  time once (:func:`time_index`; 0 is "never"); a full table drops the times no cell holds and
  renumbers in order (:func:`_compact_times`, one pass over the blocks in use);
* a block is allocated (free list, else past the high-water mark) the first time an update
  writes into it (:func:`alloc_block`, called by the ray gather and the Kalman model); a scroll
  that leaves a block all fresh returns it to the free list (:func:`clear_box`).

The pool is one anonymous mapping as large as the window, reserved, not committed
(``MAP_NORESERVE``): only written pages are resident (the blocks up to the high-water mark),
and it never moves (no copy, no regrowth inside a kernel).

The kernels get the store as one tuple, :meth:`BlockStore.args` ``= (cells, mark, table, links,
free, state, bgeom)``; ``bgeom`` = ``[lx, ly, lz, nbx, nby, nbz]`` (log2 of the block sides and
the blocks per axis); ``state`` (int64, a reserved mapping too) holds ``[0]`` the free-list
length, ``[1]`` the pool's high water, ``[2]`` the batch times, ``[3]`` the table's compaction
limit, ``[4]`` its capacity, ``[5]`` its high water, and from ``state[TIMES]`` on the times.
"""

from __future__ import annotations

import mmap
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid.cells import (
    CELL_DTYPE,
    CELL_LAYERS,
    CELL_VALUES_DTYPE,
    FRESH_CELL,
    OCC_INIT,
    T_NEVER_NS,
)
from aigtool.grid.unroll import Record, set_times, unroll_field

__all__ = ["LINK_COLUMNS", "MAX_BLOCK", "TIMES", "BlockStore", "alloc_block", "block_shape",
           "clear_box", "free_block", "register_time", "time_index"]

MAX_BLOCK = (16, 16, 8)
"""Largest block side per axis (x, y, z) in cells (docs/storage.md, "The block shape")."""

LINK_COLUMNS = 8
"""int32 per pool block: six face neighbours' pool indices (-x, +x, -y, +y, -z, +z), the block's
table index and one spare (a 32-byte row)."""

TIMES = 8
"""Index in the store's ``state`` array of batch time 0 (``T_NEVER_NS``); ``state[TIMES + i]``
is the time of index ``i``."""

MIN_TIME_LIMIT = 1 << 16
"""Batch times the table takes before its first compaction (512 KiB); after a compaction the
limit is twice the times still held, at least this."""

_REC = CELL_DTYPE.itemsize  # bytes of a record, frozen into the kernels

_MAP_NORESERVE = getattr(mmap, "MAP_NORESERVE", 0x4000)  # Linux's value; Python 3.11 lacks it
_HUGE_PAGE = 2 * 2**20


def block_shape(shape: tuple[int, int, int], max_block: tuple[int, int, int] | None = None
                ) -> tuple[int, int, int]:
    """Return the block sides: per axis the largest power of two dividing the side, capped.

    The cap is `max_block`, by default :data:`MAX_BLOCK` (read when called, so that a benchmark
    can try other shapes).
    """
    if max_block is None:
        max_block = MAX_BLOCK
    out = []
    for n, cap in zip(shape, max_block, strict=True):
        b = 1
        while n % (2 * b) == 0 and 2 * b <= cap:
            b *= 2
        out.append(b)
    return out[0], out[1], out[2]


def _reserve(nbytes: int) -> tuple[mmap.mmap, Any]:
    """Return an anonymous mapping of `nbytes` (reserved, not committed) and its byte array."""
    mm = mmap.mmap(-1, max(1, nbytes), flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS
                   | _MAP_NORESERVE)
    if nbytes >= _HUGE_PAGE and hasattr(mmap, "MADV_HUGEPAGE"):
        # Huge pages where the system grants them, as numpy asks for its large arrays: the
        # update reads a cell's neighbours across blocks, and 4 KiB pages would cost a TLB miss
        # for many of them. Resident memory then grows in steps of 2 MiB.
        mm.madvise(mmap.MADV_HUGEPAGE)
    return mm, np.frombuffer(mm, dtype=np.uint8)


class BlockStore:
    """The cells of a ring of ``shape`` slots in blocks allocated on first touch.

    Parameters
    ----------
    shape : (int, int, int)
        The ring's slots per axis (the window's shape).
    max_block : (int, int, int), optional
        Largest block side per axis (by default :data:`MAX_BLOCK`).
    """

    def __init__(self, shape: tuple[int, int, int],
                 max_block: tuple[int, int, int] | None = None) -> None:
        self.shape = (int(shape[0]), int(shape[1]), int(shape[2]))
        self.block = block_shape(self.shape, max_block)
        self.nblocks = tuple(n // b for n, b in zip(self.shape, self.block, strict=True))
        self.block_cells = self.block[0] * self.block[1] * self.block[2]
        self.n_table = self.nblocks[0] * self.nblocks[1] * self.nblocks[2]
        cap = self.n_table + 1
        self._maps = []
        mm, raw = _reserve(cap * self.block_cells * CELL_DTYPE.itemsize)
        self._maps.append(mm)
        self.cells = raw[: cap * self.block_cells * CELL_DTYPE.itemsize].view(CELL_DTYPE)
        mm, self.mark = _reserve(cap * self.block_cells)
        self._maps.append(mm)
        self.mark = self.mark[: cap * self.block_cells]
        mm, raw = _reserve(cap * LINK_COLUMNS * 4)
        self._maps.append(mm)
        self.links = raw[: cap * LINK_COLUMNS * 4].view(np.int32).reshape(cap, LINK_COLUMNS)
        mm, raw = _reserve(cap * 4)
        self._maps.append(mm)
        self.free = raw[: cap * 4].view(np.int32)
        self.table = np.zeros(self.n_table, dtype=np.int32)
        # The batch times alive are at most the window's cells and "never", so a limit of twice
        # that always leaves room after a compaction; capped by the uint32 index.
        n_cells = self.shape[0] * self.shape[1] * self.shape[2]
        t_cap = min(2**32, 2 * (n_cells + 1) + MIN_TIME_LIMIT)
        mm, raw = _reserve((TIMES + t_cap) * 8)
        self._maps.append(mm)
        self.state = raw[: (TIMES + t_cap) * 8].view(np.int64)
        # free-list length, pool high water, times, compaction limit, capacity, times' high water
        self.state[:6] = (0, 1, 1, min(t_cap, MIN_TIME_LIMIT), t_cap, 1)
        self.state[TIMES] = T_NEVER_NS
        self.bgeom = np.array([b.bit_length() - 1 for b in self.block] + list(self.nblocks),
                              dtype=np.int64)
        self.cells[: self.block_cells] = FRESH_CELL  # the shared fresh block 0

    def args(self) -> tuple[Any, ...]:
        """Return the kernels' view of the store: ``(cells, mark, table, links, free, state,
        bgeom)``."""
        return (self.cells, self.mark, self.table, self.links, self.free, self.state, self.bgeom)

    def check(self, window: Any) -> None:
        """Raise ValueError unless `window` (a :class:`~aigtool.grid.cells.Window`) has this
        store's shape: the kernels address the ring by the window's sides."""
        if tuple(window.shape) != self.shape:
            raise ValueError(f"the cells' store has shape {self.shape}, the window "
                             f"{tuple(window.shape)}")

    # ------------------------------------------------------------ figures

    @property
    def blocks_in_use(self) -> int:
        """Return the number of allocated blocks (block 0 not counted)."""
        return int(self.state[1] - 1 - self.state[0])

    @property
    def high_water(self) -> int:
        """Return the most blocks ever in use at once (what is resident of the pool)."""
        return int(self.state[1] - 1)

    def observed_cells(self) -> int:
        """Return the number of cells measured at least once (``count > 0``)."""
        used = self.cells[: (self.high_water + 1) * self.block_cells]
        return int(np.count_nonzero(used["count"]))

    def block_nbytes(self) -> int:
        """Return the bytes of one pool block: records, mark bytes and its link row."""
        return self.block_cells * (CELL_DTYPE.itemsize + 1) + LINK_COLUMNS * 4

    def times_nbytes(self) -> int:
        """Return the bytes of the counters and the table of batch times up to its high water."""
        return (TIMES + int(self.state[5])) * 8

    def nbytes(self) -> int:
        """Return the resident bytes of the store: the block table, the pool up to its high
        water and the table of batch times."""
        return (self.table.nbytes + (self.high_water + 1) * self.block_nbytes()
                + self.times_nbytes())

    # ------------------------------------------------------------ batch times

    @property
    def times(self) -> npt.NDArray[np.int64]:
        """Return a view of the table of batch times (index 0 is ``T_NEVER_NS``)."""
        return self.state[TIMES: TIMES + int(self.state[2])]

    def time_index(self, t_ns: int) -> int:
        """Return the index of batch time `t_ns` (appended unless it is the table's last) for
        Python cell models (:meth:`record`); compiled ones call :func:`time_index`."""
        return int(register_time(self.args(), t_ns))


    # ------------------------------------------------------------ dense access

    def slots_of(self, flat: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Return the (K, 3) slots (sx, sy, sz) of pool indices `flat` of allocated blocks."""
        f = np.asarray(flat, dtype=np.int64)
        lx, ly, lz, _, nby, nbz = (int(v) for v in self.bgeom)
        p = f >> (lx + ly + lz)
        fin = f & (self.block_cells - 1)
        t = self.links[p, 6].astype(np.int64)
        k = np.stack([t // (nbz * nby), (t // nbz) % nby, t % nbz], axis=1)
        i = np.stack([fin >> (ly + lz), (fin >> lz) & ((1 << ly) - 1), fin & ((1 << lz) - 1)],
                     axis=1)
        return k * np.array(self.block, dtype=np.int64) + i

    def record(self, sx: int, sy: int, sz: int) -> Any:
        """Return the writeable record of slot (sx, sy, sz), its block allocated if need be.

        For a cell model written in Python (tests, prototypes); the compiled models allocate in
        their kernels. It reads and writes ``t_last_ns`` through the table of batch times.
        """
        f = int(_flat(self.table, self.bgeom, sx, sy, sz))
        if f < self.block_cells:
            lx, ly, lz, _, nby, nbz = (int(v) for v in self.bgeom)
            t = ((sx >> lx) * nby + (sy >> ly)) * nbz + (sz >> lz)
            p = alloc_block(self.cells, self.table, self.links, self.free, self.state,
                            self.bgeom, t)
            f += int(p) * self.block_cells
        return Record(self, self.cells[f])

    def read(self, sx: int, sy: int, sz: int) -> Any:
        """Return the values of slot (sx, sy, sz) as a 0-d record of
        :data:`~aigtool.grid.cells.CELL_VALUES_DTYPE` (fresh where nothing was written)."""
        rec = self.cells[_flat(self.table, self.bgeom, sx, sy, sz)]
        out = np.zeros((), dtype=CELL_VALUES_DTYPE)
        for name in CELL_VALUES_DTYPE.names:
            out[name] = self.times[rec["t_idx"]] if name == "t_last_ns" else rec[name]
        return out

    def ring_field(self, name: str, origin: tuple[int, int, int] = (0, 0, 0),
                   planes: tuple[int, int] | None = None) -> npt.NDArray[Any]:
        """Return field `name` as a dense (nx, ny, nz) array starting at cell `origin`.

        Element ``[i, j, k]`` is the slot of cell ``origin + (i, j, k)``: with the window's
        origin this is window order (what ``map.aig`` holds); with (0, 0, 0) the ring's own
        storage order. With `planes` = (i0, i1) only the planes ``i0 <= i < i1`` are returned
        (shape (i1 - i0, ny, nz)). ``t_last_ns`` is read through the table of batch times.
        """
        i0, i1 = (0, self.shape[0]) if planes is None else planes
        shape = (i1 - i0, *self.shape[1:])
        if name == "t_last_ns":  # the cells' indices, then their times (index 0 is T_NEVER_NS)
            field, into = "t_idx", np.zeros(shape, dtype=np.uint32)
        else:
            init = {n: v for n, _, v in CELL_LAYERS}[name]
            field, into = name, np.full(shape, init, dtype=CELL_VALUES_DTYPE.fields[name][0])
        unroll_field(self.cells.view(np.uint8), _REC, self.table, self.bgeom,
                     np.array(origin, np.int64), CELL_DTYPE.fields[field][1], into.itemsize,
                     i0, i1, into.reshape(-1).view(np.uint8))
        return np.take(self.times, into) if name == "t_last_ns" else into

    def dense(self) -> npt.NDArray[Any]:
        """Return all cells' values as a dense (nx, ny, nz) array of
        :data:`~aigtool.grid.cells.CELL_VALUES_DTYPE` in the ring's storage order."""
        out = np.empty(self.shape, dtype=CELL_VALUES_DTYPE)
        for name in CELL_VALUES_DTYPE.names:
            out[name] = self.ring_field(name)
        return out

    def load_field(self, name: str, values: npt.NDArray[Any],
                   origin: tuple[int, int, int] = (0, 0, 0)) -> None:
        """Write field `name` from a dense array laid out as :meth:`ring_field` returns it.

        A block is allocated where a value differs from the fresh one (bit for bit). Writing
        ``t_last_ns`` replaces the table of batch times with the times of `values`.
        """
        if name == "t_last_ns":
            name, values = "t_idx", set_times(self.state, TIMES, MIN_TIME_LIMIT, values)
        dtype = CELL_DTYPE.fields[name][0]
        arr = np.ascontiguousarray(values, dtype=dtype)
        fresh = np.asarray(FRESH_CELL[name], dtype=dtype).reshape(1).view(np.uint8)
        _load(self.args(), np.array(origin, np.int64), CELL_DTYPE.fields[name][1],
              dtype.itemsize, arr.reshape(-1).view(np.uint8), fresh)

    def load_dense(self, records: npt.NDArray[Any]) -> None:
        """Write every cell from a dense ring-order (nx, ny, nz) array of
        :data:`~aigtool.grid.cells.CELL_VALUES_DTYPE`; free all-fresh blocks."""
        for name in CELL_VALUES_DTYPE.names:
            self.load_field(name, records[name])
        self.release_fresh()

    def release_fresh(self) -> None:
        """Return every allocated block whose cells are all fresh to the free list."""
        nx, ny, nz = self.shape
        clear_box(self.args(), 0, nx, 0, ny, 0, 0)

    def clear(self, sx: slice, sy: slice, sz: slice) -> None:
        """Reset the slots ``[sx, sy, sz]`` (plain slices) to fresh; free blocks left all fresh."""
        x0, x1, _ = sx.indices(self.shape[0])
        y0, y1, _ = sy.indices(self.shape[1])
        z0, z1, _ = sz.indices(self.shape[2])
        if x0 < x1 and y0 < y1 and z0 < z1:
            clear_box(self.args(), x0, x1, y0, y1, z0, z1)


# ---------------------------------------------------------------- kernels and their pieces


@numba.njit(inline="always")
def _flat(table, bgeom, sx, sy, sz):  # type: ignore[no-untyped-def]
    """Return the pool index of slot (sx, sy, sz) (in the fresh block 0 when unallocated)."""
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    t = ((sx >> lx) * bgeom[4] + (sy >> ly)) * bgeom[5] + (sz >> lz)
    fin = (((sx & ((1 << lx) - 1)) << (ly + lz)) | ((sy & ((1 << ly) - 1)) << lz)
           | (sz & ((1 << lz) - 1)))
    return (np.int64(table[t]) << (lx + ly + lz)) | fin


@numba.njit
def alloc_block(cells, table, links, free, state, bgeom, t):  # type: ignore[no-untyped-def]
    """Return the pool index of a fresh block now holding table entry `t`, linked to its neighbours.

    Not cached on its own: it is compiled into the cached kernels that call it, whose digest
    hashes this module (``aigtool.grid.integrate.code_digest``).
    """
    if state[0] > 0:
        state[0] -= 1
        p = np.int64(free[state[0]])
    else:
        p = state[1]
        state[1] += 1
    bc = np.int64(1) << (bgeom[0] + bgeom[1] + bgeom[2])
    base = p * bc
    for j in range(bc):
        c = cells[base + j]
        c.t_idx = 0
        c.occ = 0.5
        c.cred = 0.0
        c.count = 0
        c.sensor_mask = 0
    table[t] = p
    links[p, 6] = t
    nbx, nby, nbz = bgeom[3], bgeom[4], bgeom[5]
    kz = t % nbz
    ky = (t // nbz) % nby
    kx = t // (nbz * nby)
    for d in range(6):
        jx, jy, jz = kx, ky, kz
        step = 1 if d & 1 else -1
        if d < 2:
            jx = (kx + step) % nbx
        elif d < 4:
            jy = (ky + step) % nby
        else:
            jz = (kz + step) % nbz
        q = table[(jx * nby + jy) * nbz + jz]
        links[p, d] = q
        if q != 0:
            links[q, d ^ 1] = p
    return p


@numba.njit
def free_block(table, links, free, state, p):  # type: ignore[no-untyped-def]
    """Return None after returning pool block `p` to the free list and unlinking it."""
    table[links[p, 6]] = 0
    for d in range(6):
        q = links[p, d]
        if q != 0 and q != p:
            links[q, d ^ 1] = 0
    free[state[0]] = p
    state[0] += 1


@numba.njit
def time_index(cells, state, bgeom, t_ns):  # type: ignore[no-untyped-def]
    """Return the index of batch time `t_ns` in the store's table, appending it if it is new.

    A batch asks once, before it reads or writes a cell; the time is appended unless it is the
    table's last one. A full table (its limit, ``state[3]``) is compacted first. Not cached on
    its own (compiled into the cached kernels, as :func:`alloc_block`).
    """
    n = state[2]
    if state[TIMES + n - 1] == t_ns:
        return n - 1
    if n >= state[3]:
        n = _compact_times(cells, state, bgeom)
        if n >= state[3]:
            raise ValueError("more batch times alive in the window than a uint32 index holds")
    state[TIMES + n] = t_ns
    state[2] = n + 1
    if n + 1 > state[5]:
        state[5] = n + 1
    return n


@numba.njit(cache=True, nogil=True)
def register_time(st, t_ns):  # type: ignore[no-untyped-def]
    """Return :func:`time_index` of `t_ns` in the store `st` (``BlockStore.args()``), from Python:
    once per batch before its compute is split over threads, which then only read the table."""
    return time_index(st[0], st[5], st[6], t_ns)


@numba.njit
def _compact_times(cells, state, bgeom):  # type: ignore[no-untyped-def]
    """Return the times left after dropping those no cell holds, the indices renumbered.

    One pass over the pool's blocks up to its high-water mark (a free block is all fresh,
    index 0) marks the indices in use; the times keep their order, so a cell's time is the
    same before and after. The limit becomes twice the times left (at least
    :data:`MIN_TIME_LIMIT`, at most the capacity).
    """
    n = state[2]
    bc = np.int64(1) << (bgeom[0] + bgeom[1] + bgeom[2])
    end = state[1] * bc
    used = np.zeros(n, dtype=np.bool_)
    used[0] = True
    for f in range(bc, end):
        used[cells[f].t_idx] = True
    renum = np.zeros(n, dtype=np.uint32)
    k = 0
    for i in range(n):
        if used[i]:
            renum[i] = k
            state[TIMES + k] = state[TIMES + i]
            k += 1
    for f in range(bc, end):
        c = cells[f]
        c.t_idx = renum[c.t_idx]
    state[2] = k
    state[3] = min(state[4], max(MIN_TIME_LIMIT, 2 * k))
    return k


@numba.njit(cache=True, nogil=True)
def _load(st, origin, offset, size, values, fresh):  # type: ignore[no-untyped-def]
    """Write one field from the dense array `values` (bytes), allocating non-fresh blocks."""
    cells, _, table, links, free, state, bgeom = st
    cbytes = cells.view(np.uint8)
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    bx, by, bz = 1 << lx, 1 << ly, 1 << lz
    nbx, nby, nbz = bgeom[3], bgeom[4], bgeom[5]
    nx, ny, nz = nbx * bx, nby * by, nbz * bz
    for kx in range(nbx):
        for ky in range(nby):
            for kz in range(nbz):
                t = (kx * nby + ky) * nbz + kz
                p = np.int64(table[t])
                for ix in range(bx):
                    i = (kx * bx + ix - origin[0]) % nx
                    for iy in range(by):
                        j = (ky * by + iy - origin[1]) % ny
                        for iz in range(bz):
                            k = (kz * bz + iz - origin[2]) % nz
                            b = (((i * ny + j) * nz) + k) * size
                            if p == 0:
                                same = True
                                for m in range(size):
                                    if values[b + m] != fresh[m]:
                                        same = False
                                if same:
                                    continue
                                p = alloc_block(cells, table, links, free, state, bgeom, t)
                            a = ((p * bx * by * bz) + (ix * by + iy) * bz + iz) * _REC + offset
                            for m in range(size):
                                cbytes[a + m] = values[b + m]


@numba.njit(inline="always")
def _is_fresh(c):  # type: ignore[no-untyped-def]
    return (c.count == 0 and c.t_idx == 0 and c.occ == np.float32(0.5)
            and c.cred == 0.0 and c.sensor_mask == 0)


@numba.njit(cache=True, nogil=True)
def clear_box(st, x0, x1, y0, y1, z0, z1):  # type: ignore[no-untyped-def]
    """Reset the slots of the box ``[x0, x1) x [y0, y1) x [z0, z1)`` to fresh (no wrap).

    Every allocated block the box's columns meet is then checked, and returned to the free list
    when all its cells are fresh (an empty z range only checks).
    """
    cells, _, table, links, free, state, bgeom = st
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    bx, by, bz = 1 << lx, 1 << ly, 1 << lz
    nby, nbz = bgeom[4], bgeom[5]
    bc = bx * by * bz
    for kx in range(x0 >> lx, ((x1 - 1) >> lx) + 1):
        for ky in range(y0 >> ly, ((y1 - 1) >> ly) + 1):
            for kz in range(nbz):
                p = np.int64(table[(kx * nby + ky) * nbz + kz])
                if p == 0:
                    continue
                base = p * bc
                for ix in range(max(x0 - kx * bx, 0), min(x1 - kx * bx, bx)):
                    for iy in range(max(y0 - ky * by, 0), min(y1 - ky * by, by)):
                        for iz in range(max(z0 - kz * bz, 0), min(z1 - kz * bz, bz)):
                            c = cells[base + (ix * by + iy) * bz + iz]
                            c.t_idx = 0
                            c.occ = 0.5
                            c.cred = 0.0
                            c.count = 0
                            c.sensor_mask = 0
                fresh = True
                for j in range(bc):
                    if not _is_fresh(cells[base + j]):
                        fresh = False
                        break
                if fresh:
                    free_block(table, links, free, state, p)


assert OCC_INIT == 0.5 and int(T_NEVER_NS) == -9223372036854775808  # the kernels' literals
