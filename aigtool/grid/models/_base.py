"""What the baseline cell models share: the batch arrays, the scratch and the cache key.

Every model of :mod:`aigtool.grid.models` writes the same packed cell record as the AIG
(``occ``, ``cred``, ``count``, ``t_last_ns``, ``sensor_mask``; docs/grid.md), so that Alg. 1,
the global map, the foot maps and the map file read its map unchanged, and the window scrolls
and clears its cells like the AIG's (docs/models.md says how each model encodes its state).

The ray models reuse the grid's one DDA (:func:`aigtool.grid.raycast.gather_rays` and
``gather_foot``, which allocate the blocks of the cells they touch) with its mark byte (1 free,
3 hit): each cell gets at most one observation
per batch and a hit wins over a pass-through, as in the AIG.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid.blocks import time_index

__all__ = ["ModelScratch", "batch_arrays", "batch_index", "code_digest", "measured", "put_stats",
           "window_arrays"]


def code_digest(*modules: types.ModuleType) -> int:
    """Return the grid's digest of the numba code (and constants) of `modules` and of this module.

    A cached numba kernel holds the machine code of what it inlines (the raycast gather) but is
    keyed on its own file only; the digest, a closure variable of the kernel, keys it on the
    inlined code too: the scheme of ``aigtool.grid.integrate``, whose function this is.
    """
    from aigtool.grid.integrate import code_digest

    # This module's inline helpers (`measured`, `put_stats`) are compiled into every kernel
    # that asks for a digest here, so they are hashed too.
    return code_digest(*modules, sys.modules[__name__])


def window_arrays(window: Any) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Return ``geom`` (ox, oy, oz, nx, ny, nz) int64 and ``res`` (rx, ry, rz) float64 of `window`.

    `window` is a grid window (``geom()``/``res()``) or anything with ``origin_index``,
    ``shape`` and ``resolution_m`` (a :class:`~aigtool.grid.basemap.BaseMap`).
    """
    if hasattr(window, "geom"):
        return (np.ascontiguousarray(window.geom(), dtype=np.int64),
                np.ascontiguousarray(window.res(), dtype=np.float64))
    return (np.array([*window.origin_index, *window.shape], dtype=np.int64),
            np.array(window.resolution_m, dtype=np.float64))


@numba.njit(inline="always")
def batch_index(st, t_ns):  # type: ignore[no-untyped-def]
    """Return the index of batch time `t_ns` in the table of the store `st` (a
    ``BlockStore.args()`` tuple), what :func:`measured` writes; ask once per batch, before
    reading or writing a cell (:func:`aigtool.grid.blocks.time_index`)."""
    return time_index(st[0], st[5], st[6], t_ns)


@numba.njit(inline="always")
def measured(c, mark, f, t_idx, bit):  # type: ignore[no-untyped-def]
    """Return None after writing the meta of a measured cell and clearing its mark byte.

    The tail every ray model shares (docs/grid.md): ``count + 1`` saturating at 65535,
    ``t_last_ns`` = the batch's time (its index `t_idx`, :func:`batch_index`),
    ``sensor_mask |= bit`` and ``mark[f] = 0``, so that the mark is 0 again between batches.
    `c` is the cell record of flat slot `f`. Not cached on its own: it is inlined into the
    cached kernels, whose digest hashes this module.
    """
    count = np.int64(c.count)
    if count < 65535:
        c.count = count + 1
    c.t_idx = t_idx
    c.sensor_mask = np.int64(c.sensor_mask) | bit
    mark[f] = 0


@numba.njit(inline="always")
def put_stats(stats, i, hits, n, n_clipped):  # type: ignore[no-untyped-def]
    """Return None after writing batch `i`'s hits, free cells and clipped rays into `stats`."""
    stats[i, 0] = hits
    stats[i, 1] = n - hits
    stats[i, 2] = n_clipped


_FIELDS = ("is_foot", "ray_start", "ray_stop", "origins_m", "ends_m", "soles_m",
           "foot_height_m", "kinds", "t_ns", "motion")


def batch_arrays(batches: Any) -> tuple[npt.NDArray[Any], ...]:
    """Return the ten validated batch arrays of `batches` in the kernels' order.

    `batches` has the attributes ``is_foot, ray_start, ray_stop, origins_m, ends_m, soles_m,
    foot_height_m, kinds, t_ns, motion`` (the grid's ``Batches``), already validated.
    """
    return tuple(getattr(batches, name) for name in _FIELDS)


class ModelScratch:
    """The scratch of a ray model: the touched list (it grows with the largest batch seen).

    The mark bytes live with the cells in the map's :class:`~aigtool.grid.blocks.BlockStore`
    (0 between batches: the kernels reset every byte they set).
    """

    def __init__(self) -> None:
        self.touched = np.empty(4096, dtype=np.int64)
