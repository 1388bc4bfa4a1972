"""Dense copies of a block store's fields: the ring unrolled, a slab at a time, and time indices.

The kernels of :class:`~aigtool.grid.blocks.BlockStore`'s dense access (``ring_field``,
``load_field``) that call nothing of the store's own kernels: every size they need comes in as
an argument, so their numba cache entries (keyed on this file) cannot hold a stale constant of
another module. A window-order slab ``[i0, i1)`` along x lets a map writer hold a few planes of
a layer instead of the whole window (docs/storage.md, "map.aig keeps its bytes").
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["index_of", "unroll_field", "unroll_times"]


@numba.njit(cache=True, nogil=True)
def unroll_field(cbytes, rec, table, bgeom, origin, offset, size, i0, i1,  # type: ignore[no-untyped-def]
                 out):
    """Return None after copying one field of the allocated blocks into the bytes `out`.

    `cbytes` are the pool's records (`rec` bytes each) as bytes, the field `size` bytes at
    `offset` in a record; `out` holds the planes ``i0 <= i < i1`` (x from `origin`) of the dense
    (nx, ny, nz) array, already filled with the fresh value.
    """
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    bx, by, bz = 1 << lx, 1 << ly, 1 << lz
    nbx, nby, nbz = bgeom[3], bgeom[4], bgeom[5]
    nx, ny, nz = nbx * bx, nby * by, nbz * bz
    for kx in range(nbx):
        for ix in range(bx):
            i = (kx * bx + ix - origin[0]) % nx
            if i < i0 or i >= i1:
                continue
            for ky in range(nby):
                for kz in range(nbz):
                    p = np.int64(table[(kx * nby + ky) * nbz + kz])
                    if p == 0:
                        continue
                    src = p * bx * by * bz
                    for iy in range(by):
                        j = (ky * by + iy - origin[1]) % ny
                        row = ((i - i0) * ny + j) * nz
                        for iz in range(bz):
                            k = (kz * bz + iz - origin[2]) % nz
                            a = (src + (ix * by + iy) * bz + iz) * rec + offset
                            b = (row + k) * size
                            for m in range(size):
                                out[b + m] = cbytes[a + m]


@numba.njit(cache=True, nogil=True)
def unroll_times(cells, table, bgeom, origin, times, i0, i1, out):  # type: ignore[no-untyped-def]
    """Return None after writing the time of each cell of the allocated blocks into `out`.

    As :func:`unroll_field`, for the int64 time ``times[t_idx]`` of each cell record.
    """
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    bx, by, bz = 1 << lx, 1 << ly, 1 << lz
    nbx, nby, nbz = bgeom[3], bgeom[4], bgeom[5]
    nx, ny, nz = nbx * bx, nby * by, nbz * bz
    for kx in range(nbx):
        for ix in range(bx):
            i = (kx * bx + ix - origin[0]) % nx
            if i < i0 or i >= i1:
                continue
            for ky in range(nby):
                for kz in range(nbz):
                    p = np.int64(table[(kx * nby + ky) * nbz + kz])
                    if p == 0:
                        continue
                    src = p * bx * by * bz
                    for iy in range(by):
                        j = (ky * by + iy - origin[1]) % ny
                        row = ((i - i0) * ny + j) * nz
                        for iz in range(bz):
                            k = (kz * bz + iz - origin[2]) % nz
                            out[row + k] = times[cells[src + (ix * by + iy) * bz + iz].t_idx]


@numba.njit(cache=True, nogil=True)
def index_of(values, uniq, out):  # type: ignore[no-untyped-def]
    """Return None after writing the table index of each time of `values` into `out`.

    0 for ``T_NEVER_NS``, else 1 + the time's place in the ascending array `uniq` (binary
    search).
    """
    for m in range(values.shape[0]):
        v = values[m]
        if v == -9223372036854775808:
            out[m] = 0
        else:
            out[m] = 1 + np.searchsorted(uniq, v)
