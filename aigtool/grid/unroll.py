"""Dense copies of a block store's fields: the ring unrolled, a slab at a time, and time indices.

The kernels of :class:`~aigtool.grid.blocks.BlockStore`'s dense access (``ring_field``,
``load_field``) that call nothing of the store's own kernels: every size they need comes in as
an argument, so their numba cache entries (keyed on this file) cannot hold a stale constant of
another module. A window-order slab ``[i0, i1)`` along x lets a map writer hold a few planes of
a layer instead of the whole window (docs/storage.md, "map.aig keeps its bytes").
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)

__all__ = ["Record", "index_of", "set_times", "unroll_field"]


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


def set_times(state: npt.NDArray[np.int64], times0: int, min_limit: int,
              values: npt.NDArray[np.int64]) -> npt.NDArray[np.uint32]:
    """Return the indices of the times `values` (any shape) in a new table of them.

    The table is written into a store's `state` from ``state[times0]`` on: ``T_NEVER_NS``
    first, then every other time of `values` once, ascending; its counters as
    ``aigtool.grid.blocks`` keeps them (``[2]`` times, ``[3]`` limit, ``[4]`` capacity, ``[5]``
    high water; the limit twice the times, at least `min_limit`).
    """
    arr = np.ascontiguousarray(values, dtype=np.int64)
    uniq = np.unique(arr[arr != np.iinfo(np.int64).min])
    n = 1 + uniq.size
    state[times0 + 1: times0 + n] = uniq
    state[2] = n
    state[3] = min(int(state[4]), max(min_limit, 2 * n))
    state[5] = max(int(state[5]), n)
    out = np.empty(arr.shape, dtype=np.uint32)
    index_of(arr.reshape(-1), uniq, out.reshape(-1))
    return out


class Record:
    """A writeable cell record of the store that reads and writes ``t_last_ns`` as a time
    (through the table of batch times) and every other field as it is."""

    def __init__(self, store: Any, rec: Any) -> None:
        self._store = store
        self._rec = rec

    def __getitem__(self, name: str) -> Any:
        if name == "t_last_ns":
            return self._store.times[self._rec["t_idx"]]
        return self._rec[name]

    def __setitem__(self, name: str, value: Any) -> None:
        if name == "t_last_ns":
            self._rec["t_idx"] = self._store.time_index(int(value))
        else:
            self._rec[name] = value
