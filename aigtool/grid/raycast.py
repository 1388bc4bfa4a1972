"""Ray traversal of the base-map window: clipping, exact 3D DDA and the batch marks.

The free space of a range reading is walked with the exact voxel traversal of Amanatides and Woo
("A fast voxel traversal algorithm for ray tracing", 1987) over the anisotropic grid (cell sides
rx, ry, rz): it visits exactly the cells whose box the segment from the sensor origin to the hit
point intersects, in order. The rules (docs/grid.md):

* the segment is clipped to the window; parts outside are ignored; a hit outside the window
  gives no hit (the ray then marks free cells up to where it leaves the window);
* the cell holding the origin gets no observation, the cell holding the end point gets the hit,
  every cell strictly between gets a free observation;
* a crossing exactly through an edge or corner steps x first, then y, then z (deterministic; a
  diagonal neighbour touched only at a point is skipped).

The gather kernels do not update cells: they record every touched cell once in a list and keep
its observation in a per-cell mark byte (1 = free, 3 = hit; a hit wins), which
:mod:`aigtool.grid.integrate` turns into eq. 1-3 updates. :func:`ray_cells` exposes the traversal
of one ray for tests and tools.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid.blocks import BlockStore, alloc_block
from aigtool.grid.index import MAX_COORD_M

__all__ = ["CODE_SHIFT", "FLAT_MASK", "RayCells", "gather_foot", "gather_rays", "grow",
           "ray_cells"]


@numba.njit(cache=True)
def grow(buf: Any, need: int) -> Any:
    """Return `buf`, or a copy at least `need` long (doubling) when it is shorter."""
    if buf.shape[0] >= need:
        return buf
    cap = max(need, 2 * buf.shape[0], 1024)
    out = np.empty(cap, dtype=buf.dtype)
    out[: buf.shape[0]] = buf
    return out


# A touched-list entry packs the cell's pool index (low 48 bits, aigtool.grid.blocks) with a
# 12-bit neighbour code, so that the compute phase needs no integer division: bits 0-5 say which
# face neighbour (-x, +x, -y, +y, -z, +z) lies inside the window, bits 6-11 whether the slot is
# the first or last of its block along that axis (the neighbour then lies in the next block,
# found through the block's links).
CODE_SHIFT = 48
FLAT_MASK = (1 << 48) - 1

RAY_CHUNK = 64  # rays walked between two checks of the touched list's room (gather_rays)


@numba.njit(inline="always")
def _face_bits(s, m, first, last):  # type: ignore[no-untyped-def]
    """Return the code bits of slot `s` at the low / high face of its block (mask `m`)."""
    c = 0
    if s & m == 0:
        c |= first
    if s & m == m:
        c |= last
    return c


@numba.njit(inline="always")
def _entry(f, cx, cy, cz, sx, sy, sz, geom, bgeom):  # type: ignore[no-untyped-def]
    """Return the touched-list entry of pool index `f` holding cell (cx, cy, cz) at (sx, sy, sz)."""
    ox, oy, oz, nx, ny, nz = geom[0], geom[1], geom[2], geom[3], geom[4], geom[5]
    code = 0
    if cx != ox:
        code |= 1
    if cx != ox + nx - 1:
        code |= 2
    if cy != oy:
        code |= 4
    if cy != oy + ny - 1:
        code |= 8
    if cz != oz:
        code |= 16
    if cz != oz + nz - 1:
        code |= 32
    code |= _face_bits(sx, (1 << bgeom[0]) - 1, 64, 128)
    code |= _face_bits(sy, (1 << bgeom[1]) - 1, 256, 512)
    code |= _face_bits(sz, (1 << bgeom[2]) - 1, 1024, 2048)
    return f | (code << CODE_SHIFT)


@numba.njit
def _code_tables(geom, bgeom):  # type: ignore[no-untyped-def]
    """Return per-axis tables of the neighbour-code bits, indexed by window position.

    ``code = xcode[gx - ox] | ycode[gy - oy] | zcode[gz - oz]`` equals :func:`_entry`'s code.
    """
    out = []
    for a, has_lo, has_hi, first, last in ((0, 1, 2, 64, 128), (1, 4, 8, 256, 512),
                                          (2, 16, 32, 1024, 2048)):
        o, size, m = geom[a], geom[3 + a], (1 << bgeom[a]) - 1
        t = np.zeros(size, dtype=np.int64)
        s = o % size  # the slot of window position i, (o + i) % size, kept without a division
        for i in range(size):
            c = _face_bits(s, m, first, last)
            s = 0 if s == size - 1 else s + 1
            if i != 0:
                c |= has_lo
            if i != size - 1:
                c |= has_hi
            t[i] = c
        out.append(t)
    return out[0], out[1], out[2]


@numba.njit(inline="always")
def _slab(p, d, lo, hi, t0, t1, outside):  # type: ignore[no-untyped-def]
    """Return (t0, t1, outside): ``[t0, t1]`` of ``p + t d`` clipped to ``[lo, hi)`` on one axis."""
    if d == 0.0:
        if p < lo or p >= hi:
            outside = True
    else:
        ta = (lo - p) / d
        tb = (hi - p) / d
        if ta > tb:
            ta, tb = tb, ta
        if ta > t0:
            t0 = ta
        if tb < t1:
            t1 = tb
    return t0, t1, outside


@numba.njit(inline="always")
def _dda_axis(c, r, p, d):  # type: ignore[no-untyped-def]
    """Return (step, t of the first boundary crossed, t per cell) of one axis of the walk."""
    if d > 0.0:
        return 1, ((c + 1) * r - p) / d, r / d
    if d < 0.0:
        return -1, (c * r - p) / d, -r / d
    return 0, np.inf, np.inf


@numba.njit(inline="always")
def _locate(table, bgeom, sx, sy, sz):  # type: ignore[no-untyped-def]
    """Return (table index, pool block, pool index) of slot (sx, sy, sz); block 0 if unallocated."""
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    t = ((sx >> lx) * bgeom[4] + (sy >> ly)) * bgeom[5] + (sz >> lz)
    p = np.int64(table[t])
    fin = (((sx & ((1 << lx) - 1)) << (ly + lz)) | ((sy & ((1 << ly) - 1)) << lz)
           | (sz & ((1 << lz) - 1)))
    return t, p, (p << (lx + ly + lz)) | fin


@numba.njit(inline="always")
def _cell_in(x, y, z, rx, ry, rz, ox, oy, oz, nx, ny, nz):  # type: ignore[no-untyped-def]
    """Return the cell (cx, cy, cz) of a point and whether it lies inside the window.

    Scalars only: an array handed to an inlined helper costs two atomic reference-count
    operations per call (see :func:`gather_rays`).
    """
    cx = int(math.floor(x / rx))
    cy = int(math.floor(y / ry))
    cz = int(math.floor(z / rz))
    return cx, cy, cz, ((ox <= cx < ox + nx) and (oy <= cy < oy + ny) and (oz <= cz < oz + nz))


@numba.njit(inline="always")
def _slot(i, s0, size):  # type: ignore[no-untyped-def]
    """Return the ring slot of window position `i` in [0, size), the first one in slot `s0`."""
    s = i + s0
    return s - size if s >= size else s


@numba.njit(inline="always")
def _enter(px, py, pz, dx, dy, dz, ex, ey, ez, rx, ry, rz,  # type: ignore[no-untyped-def]
           ox, oy, oz, nx, ny, nz):
    """Return (walk, cx, cy, cz, origin_in, has_hit): where the ray p + t d enters the window.

    `walk` is False for a ray that gives no observation (it misses the window, or leaves the
    origin's cell only outside it); (cx, cy, cz) is the origin's cell when `origin_in`, else
    the cell where the clipped segment starts. Scalars only (see :func:`_cell_in`).
    """
    # Slab clipping of the segment p + t d, t in [0, 1], against the window box.
    t0, t1, outside = _slab(px, dx, ox * rx, (ox + nx) * rx, 0.0, 1.0, False)
    t0, t1, outside = _slab(py, dy, oy * ry, (oy + ny) * ry, t0, t1, outside)
    t0, t1, outside = _slab(pz, dz, oz * rz, (oz + nz) * rz, t0, t1, outside)
    # The end cell decides whether there is a hit; computed like every other cell index.
    _, _, _, has_hit = _cell_in(ex, ey, ez, rx, ry, rz, ox, oy, oz, nx, ny, nz)
    cx, cy, cz, origin_in = _cell_in(px, py, pz, rx, ry, rz, ox, oy, oz, nx, ny, nz)
    if outside or t0 > t1 or (t0 == t1 and not has_hit):
        if not has_hit:
            return False, cx, cy, cz, origin_in, has_hit
        # Only rounding puts an end cell in a box the segment misses: walk from that cell.
        t0 = 1.0
    if not origin_in:
        # Enter at the clipped start; rounding at the boundary may land one cell outside.
        cx = min(max(int(math.floor((px + t0 * dx) / rx)), ox), ox + nx - 1)
        cy = min(max(int(math.floor((py + t0 * dy) / ry)), oy), oy + ny - 1)
        cz = min(max(int(math.floor((pz + t0 * dz) / rz)), oz), oz + nz - 1)
    return True, cx, cy, cz, origin_in, has_hit


@numba.njit
def _first_touch(st, t, f):  # type: ignore[no-untyped-def]
    """Return (p, f) after allocating a block for table entry `t`; `f` moves from block 0 to p.

    Not inlined: it runs once per block, and an inlined copy would hand the store's arrays
    to the walk's every step (see :func:`gather_rays`).
    """
    cells, _, table, links, free, state, bgeom = st
    p = alloc_block(cells, table, links, free, state, bgeom, t)
    return p, f + (p << (bgeom[0] + bgeom[1] + bgeom[2]))


@numba.njit(inline="always")
def _append(mark, touched, n, f, code, obs):  # type: ignore[no-untyped-def]
    """Return the new list length after recording pool index `f` (observation bits `obs`) once.

    Branch-free "append if new": the entry is written at `n` either way, and `n` only grows
    when the cell was not marked yet (a later ray then overwrites the spare entry).
    """
    m = mark[f]
    touched[n] = f | (code << CODE_SHIFT)
    mark[f] = m | obs
    return n + np.int64(m == 0)


# Not cached on its own (it calls aigtool.grid.blocks.alloc_block): compiled into the cached
# batch kernels, whose digest hashes this module and the blocks module.
# The store's arrays are unpacked once: an array handed to an inlined helper at every step
# costs an atomic reference-count increment and decrement per array and step (docs/
# performance.md, "Grid insertion vs OctoMap"), so the walk passes only `mark` and `touched`
# to `_append` and calls `_first_touch` on the rare first touch of a block.
# Inside the step loop (docs/performance.md, "The walk: fewer instructions per step"): the axis
# test leads straight into that axis' step (the record of the current cell is written out in
# each of the three branches, so the choice is branched on once, not twice); each axis keeps its
# neighbour-code bits and the steps left in the current block, so a step inside a block is an
# add and one table load of the code, and only a step into the next block reads the block
# table; a ray leaves the window when a cell index reaches the one past the window in its
# direction (one compare).
# One function for the whole walk of a batch on purpose (a speed choice): the DDA state of a ray
# stays in registers across the clipping, the setup and the steps, and every helper above is
# inlined. Moving the clipping, setup and append into those helpers measured the same speed
# (docs/performance.md); the step loop itself is what stays whole.
@numba.njit
def gather_rays(st, geom, res, origins, ends, touched, n):  # type: ignore[no-untyped-def]
    """Walk the rays, mark each touched cell once; return (n, n_clipped, touched).

    `st`: the store's kernel tuple (``BlockStore.args``; a block is allocated when a ray first
    records a cell in it, its mark bytes: 1 free, 3 hit); `geom` = (ox, oy, oz, nx, ny, nz)."""
    mark, table, bgeom = st[1], st[2], st[6]  # unpacked once (see above)
    ox, oy, oz, nx, ny, nz = geom[0], geom[1], geom[2], geom[3], geom[4], geom[5]
    rx, ry, rz = res[0], res[1], res[2]
    lx, ly, lz, nbx, nby, nbz = bgeom[0], bgeom[1], bgeom[2], bgeom[3], bgeom[4], bgeom[5]
    mx, my, mz = (1 << lx) - 1, (1 << ly) - 1, (1 << lz) - 1
    xs, ys = np.int64(1) << (ly + lz), np.int64(1) << lz  # strides of x and y inside a block
    lbc = lx + ly + lz
    fmask = (np.int64(1) << lbc) - 1  # a pool index's place inside its block
    jx, jy, jz = mx * xs, my * ys, np.int64(mz)  # from one face of a block to the opposite one
    max_cells = nx + ny + nz  # a DDA inside the box visits fewer cells than this
    xcode, ycode, zcode = _code_tables(geom, bgeom)
    sox, soy, soz = ox % nx, oy % ny, oz % nz  # the slots of the window's first cells
    n_clipped = 0
    # `touched` grows once per chunk of rays (per ray, it costs atomic reference counts).
    for c0 in range(0, origins.shape[0], RAY_CHUNK):
        c1 = min(c0 + RAY_CHUNK, origins.shape[0])
        if n + (c1 - c0) * max_cells > touched.shape[0]:
            touched = grow(touched, n + (c1 - c0) * max_cells)
        for i in range(c0, c1):
            px, py, pz = origins[i, 0], origins[i, 1], origins[i, 2]
            dx, dy, dz = ends[i, 0] - px, ends[i, 1] - py, ends[i, 2] - pz
            walk, cx, cy, cz, origin_in, has_hit = _enter(
                px, py, pz, dx, dy, dz, ends[i, 0], ends[i, 1], ends[i, 2], rx, ry, rz, ox, oy, oz,
                nx, ny, nz)
            if not (origin_in and has_hit):
                n_clipped += 1
            if not walk:
                continue
            # Per-axis DDA state; parameters t stay those of the unclipped segment.
            stx, tmx, tdx = _dda_axis(cx, rx, px, dx)
            sty, tmy, tdy = _dda_axis(cy, ry, py, dy)
            stz, tmz, tdz = _dda_axis(cz, rz, pz, dz)
            # The slots cx % nx, ...: cx lies in the window here, so one wrap, not a division.
            sx, sy, sz = _slot(cx - ox, sox, nx), _slot(cy - oy, soy, ny), _slot(cz - oz, soz, nz)
            t, p, f = _locate(table, bgeom, sx, sy, sz)
            # The current block's coordinates and the steps left inside it per axis (a step
            # into the next block, which may wrap the ring, looks the table up; others add).
            bxi, byi, bzi = sx >> lx, sy >> ly, sz >> lz
            kdx = (mx - (sx & mx)) if stx > 0 else (sx & mx)
            kdy = (my - (sy & my)) if sty > 0 else (sy & my)
            kdz = (mz - (sz & mz)) if stz > 0 else (sz & mz)
            fx, fy, fz = stx * xs, sty * ys, np.int64(stz)
            # The cell index one past the window on each axis, in the ray's direction.
            ex = ox + nx if stx > 0 else ox - 1
            ey = oy + ny if sty > 0 else oy - 1
            ez = oz + nz if stz > 0 else oz - 1
            kx, ky, kz = xcode[cx - ox], ycode[cy - oy], zcode[cz - oz]  # the cell's code bits
            skip = origin_in  # the origin's own cell gets no free observation
            left = False
            while True:
                # The axis whose boundary the ray crosses first (ties: x, then y, then z); past
                # the end point (t > 1) the current cell holds it.
                if tmx <= tmy and tmx <= tmz:
                    if tmx > 1.0:
                        break
                    if skip:
                        skip = False
                    else:
                        if p == 0:  # a block never touched: allocated at its first record
                            p, f = _first_touch(st, t, f)
                        n = _append(mark, touched, n, f, kx | ky | kz, 1)
                    cx += stx
                    if cx == ex:
                        left = True
                        break
                    tmx += tdx
                    kx = xcode[cx - ox]
                    if kdx == 0:
                        bxi += stx
                        bxi = 0 if bxi == nbx else (nbx - 1 if bxi < 0 else bxi)
                        t = (bxi * nby + byi) * nbz + bzi
                        p = np.int64(table[t])
                        f = (p << lbc) | ((f & fmask) - stx * jx)
                        kdx = mx
                    else:
                        kdx -= 1
                        f += fx
                elif tmy <= tmz:
                    if tmy > 1.0:
                        break
                    if skip:
                        skip = False
                    else:
                        if p == 0:  # a block never touched: allocated at its first record
                            p, f = _first_touch(st, t, f)
                        n = _append(mark, touched, n, f, kx | ky | kz, 1)
                    cy += sty
                    if cy == ey:
                        left = True
                        break
                    tmy += tdy
                    ky = ycode[cy - oy]
                    if kdy == 0:
                        byi += sty
                        byi = 0 if byi == nby else (nby - 1 if byi < 0 else byi)
                        t = (bxi * nby + byi) * nbz + bzi
                        p = np.int64(table[t])
                        f = (p << lbc) | ((f & fmask) - sty * jy)
                        kdy = my
                    else:
                        kdy -= 1
                        f += fy
                else:
                    if tmz > 1.0:
                        break
                    if skip:
                        skip = False
                    else:
                        if p == 0:  # a block never touched: allocated at its first record
                            p, f = _first_touch(st, t, f)
                        n = _append(mark, touched, n, f, kx | ky | kz, 1)
                    cz += stz
                    if cz == ez:
                        left = True
                        break
                    tmz += tdz
                    kz = zcode[cz - oz]
                    if kdz == 0:
                        bzi += stz
                        bzi = 0 if bzi == nbz else (nbz - 1 if bzi < 0 else bzi)
                        t = (bxi * nby + byi) * nbz + bzi
                        p = np.int64(table[t])
                        f = (p << lbc) | ((f & fmask) - stz * jz)
                        kdz = mz
                    else:
                        kdz -= 1
                        f += fz
            if not left and (has_hit or not skip):
                # The end cell: the hit (wins over a pass-through), or free if rounding put it out.
                if p == 0:
                    p, f = _first_touch(st, t, f)
                n = _append(mark, touched, n, f, kx | ky | kz, 3 if has_hit else 1)
    return n, n_clipped, touched


@numba.njit
def gather_foot(st, geom, res, sole, foot_height_m, touched, n):  # type: ignore[no-untyped-def]
    """Mark the sole cell (hit) and the cells above it up to the foot's top (free).

    Returns (n, n_clipped, touched) like :func:`gather_rays` (not cached on its own either).
    """
    cells, mark, table, links, free, state, bgeom = st
    ox, oy, oz = geom[0], geom[1], geom[2]
    nx, ny, nz = geom[3], geom[4], geom[5]
    cx = int(math.floor(sole[0] / res[0]))
    cy = int(math.floor(sole[1] / res[1]))
    cz = int(math.floor(sole[2] / res[2]))
    top = int(math.floor((sole[2] + foot_height_m) / res[2]))
    if not (ox <= cx < ox + nx and oy <= cy < oy + ny):
        return n, 1, touched
    clipped = 1 if (cz < oz or cz >= oz + nz or top >= oz + nz) else 0
    if n + (top - cz + 1) > touched.shape[0]:
        touched = grow(touched, n + (top - cz + 1))
    sx, sy = cx % nx, cy % ny
    lbc = bgeom[0] + bgeom[1] + bgeom[2]
    for gz in range(max(cz, oz), min(top, oz + nz - 1) + 1):
        sz = gz % nz
        t, p, f = _locate(table, bgeom, sx, sy, sz)
        if p == 0:
            p = alloc_block(cells, table, links, free, state, bgeom, t)
            f += p << lbc
        if mark[f] == 0:
            touched[n] = _entry(f, cx, cy, gz, sx, sy, sz, geom, bgeom)
            n += 1
        mark[f] |= 3 if gz == cz else 1
    return n, clipped, touched


@dataclass(frozen=True)
class RayCells:
    """The cells one ray gives observations to, in traversal order.

    Attributes
    ----------
    cells : ndarray, shape (K, 3), int64
        Unbounded cell indices (gx, gy, gz), from the origin side to the end.
    hit : ndarray, shape (K,), bool
        True for the hit cell (at most one, the last), False for free cells.
    clipped : bool
        Whether any part of the segment lay outside the window.
    """

    cells: npt.NDArray[np.int64]
    hit: npt.NDArray[np.bool_]
    clipped: bool


def ray_cells(origin_m: npt.ArrayLike, end_m: npt.ArrayLike,
              resolution_m: tuple[float, float, float],
              window_origin: tuple[int, int, int],
              window_shape: tuple[int, int, int]) -> RayCells:
    """Return the cells that one ray from `origin_m` to the hit `end_m` observes in a window.

    Runs the same gather kernel as a batch of one ray (origin cell excluded, hit cell last).

    Parameters
    ----------
    origin_m, end_m : array_like, shape (3,)
        Sensor origin and hit point, metres, world frame.
    resolution_m : (float, float, float)
        Cell sides rx, ry, rz in metres.
    window_origin : (int, int, int)
        Cell index of the window's lower corner.
    window_shape : (int, int, int)
        Window size in cells (nx, ny, nz).

    Returns
    -------
    RayCells

    Examples
    --------
    A vertical ray through 1 cm layers: the origin's cell is skipped, the hit comes last.

    >>> rc = ray_cells((0.012, 0.013, 0.1555), (0.012, 0.013, 0.0555), (0.05, 0.05, 0.01),
    ...                (-10, -10, -25), (20, 20, 50))
    >>> rc.cells[[0, -1]].tolist(), int(rc.hit.sum()), rc.clipped
    ([[0, 0, 14], [0, 0, 5]], 1, False)
    """
    o = np.ascontiguousarray(origin_m, dtype=np.float64).reshape(1, 3)
    e = np.ascontiguousarray(end_m, dtype=np.float64).reshape(1, 3)
    if not (np.isfinite(o).all() and np.isfinite(e).all()) or max(
            np.abs(o).max(), np.abs(e).max()) > MAX_COORD_M:
        raise ValueError(f"origin_m and end_m must be 3 finite coordinates within "
                         f"+-{MAX_COORD_M:g} m")
    nx, ny, nz = (int(v) for v in window_shape)
    if min(nx, ny, nz) < 1:
        raise ValueError(f"window_shape must be positive, got {window_shape}")
    geom = np.array([*window_origin, nx, ny, nz], dtype=np.int64)
    res = np.asarray(resolution_m, dtype=np.float64)
    store = BlockStore((nx, ny, nz))
    n, clipped, touched = gather_rays(store.args(), geom, res, o, e,
                                      np.empty(nx + ny + nz, np.int64), 0)
    flat = touched[:n] & FLAT_MASK
    hit = (store.mark[flat] & 2) != 0
    slots = store.slots_of(flat)
    # Slot -> cell index: the unique g in [origin, origin + n) with g mod n == slot.
    cells = np.empty((n, 3), dtype=np.int64)
    for a in range(3):
        o_a, n_a = int(geom[a]), int(geom[3 + a])
        cells[:, a] = o_a + np.mod(slots[:, a] - o_a, n_a)
    return RayCells(cells, hit, bool(clipped))
