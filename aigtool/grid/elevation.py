"""Alg. 1 of the paper: the elevation and credibility of base-map columns.

The elevation of a column is the centre height of its highest cell with ``occ >= occ_min``
within a height range; its credibility is that cell's ``cred``. No such cell: elevation NaN
(undefined), credibility 0. For a foot environment map the range is what the leg can reach from
its current foot height; for the global map it is the whole height span of the window.

A cell belongs to a range ``[z_lo_m, z_hi_m]`` when its centre lies in it (closed interval).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid.cells import T_NEVER_NS, CellGrid

__all__ = ["T_NEVER_NS", "ColumnElevation", "column_elevation", "z_range_cells"]


@dataclass(frozen=True)
class ColumnElevation:
    """Alg. 1 over a block of columns: elevation, credibility and time of the newest measurement.

    Attributes
    ----------
    elevation_m : ndarray, shape (bx, by), float64
        Centre height (world frame z, metres) of the highest cell with occ >= occ_min inside
        the range; NaN when there is none or the column is outside the window.
    credibility : ndarray, shape (bx, by), float64
        That cell's cred; 0 where the elevation is undefined.
    t_ns : ndarray, shape (bx, by), int64
        Newest ``t_last`` of the column's cells inside the range (``T_NEVER_NS`` if none was
        measured); the "freshest data" time used when maps are combined.
    gx0, gy0 : int
        Cell index of element [0, 0].
    """

    elevation_m: npt.NDArray[np.float64]
    credibility: npt.NDArray[np.float64]
    t_ns: npt.NDArray[np.int64]
    gx0: int
    gy0: int


def z_range_cells(z_lo_m: float, z_hi_m: float, resolution_z_m: float) -> tuple[int, int]:
    """Return the first and last cell index (inclusive) whose centre lies in ``[z_lo_m, z_hi_m]``.

    The result is empty (first > last) when no centre lies in the range.
    """
    if not (math.isfinite(z_lo_m) and math.isfinite(z_hi_m)):
        raise ValueError(f"height range must be finite, got [{z_lo_m}, {z_hi_m}]")
    first = math.ceil(z_lo_m / resolution_z_m - 0.5)
    last = math.floor(z_hi_m / resolution_z_m - 0.5)
    return int(first), int(last)


@numba.njit(cache=True, nogil=True)
def _elevation_kernel(cells, table, bgeom, times, geom, res_z, gx0, gy0, gz_lo, gz_hi,  # type: ignore[no-untyped-def]
                      occ_min, out_h, out_c, out_t):
    """Fill out_h/out_c/out_t (bx, by) for the columns starting at (gx0, gy0), in place.

    The cells are those of a :class:`~aigtool.grid.blocks.BlockStore`; a block never touched is
    all fresh (occ ``OCC_INIT``, never measured), so it is skipped unless a fresh cell counts as
    occupied (``occ_min <= OCC_INIT``), when it is read like any other.
    """
    ox, oy, oz = geom[0], geom[1], geom[2]
    nx, ny, nz = geom[3], geom[4], geom[5]
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    lbc = lx + ly + lz
    mz = (1 << lz) - 1
    z_top = min(gz_hi, oz + nz - 1)
    z_bot = max(gz_lo, oz)
    never = np.iinfo(np.int64).min
    fresh_counts = np.float64(np.float32(0.5)) >= occ_min
    for i in range(out_h.shape[0]):
        gx = gx0 + i
        for j in range(out_h.shape[1]):
            gy = gy0 + j
            out_h[i, j] = np.nan
            out_c[i, j] = 0.0
            out_t[i, j] = never
            if gx < ox or gx >= ox + nx or gy < oy or gy >= oy + ny:
                continue
            sx = gx % nx
            sy = gy % ny
            tcol = ((sx >> lx) * bgeom[4] + (sy >> ly)) * bgeom[5]
            fcol = ((sx & ((1 << lx) - 1)) << (ly + lz)) | ((sy & ((1 << ly) - 1)) << lz)
            found = False
            t_max = never
            for gz in range(z_top, z_bot - 1, -1):
                sz = gz % nz
                p = np.int64(table[tcol + (sz >> lz)])
                if p == 0 and (found or not fresh_counts):
                    continue
                c = cells[(p << lbc) | fcol | (sz & mz)]
                t = times[c.t_idx]
                if t > t_max:
                    t_max = t
                if not found and np.float64(c.occ) >= occ_min:
                    out_h[i, j] = (gz + 0.5) * res_z
                    out_c[i, j] = np.float64(c.cred)
                    found = True
            out_t[i, j] = t_max


def column_elevation(bmap: CellGrid, gx0: int, gy0: int, bx: int, by: int, *,
                     z_lo_m: float | None = None, z_hi_m: float | None = None,
                     occ_min: float | None = None) -> ColumnElevation:
    """Return Alg. 1 (elevation, credibility, newest time) for a block of base-map columns.

    Parameters
    ----------
    bmap : CellGrid
        The base map (read only), or any grid of cells with a window and ``occ_min``.
    gx0, gy0 : int
        Cell index (unbounded, x and y) of the block's first column.
    bx, by : int
        Block size in columns, >= 0. Columns outside the window come back undefined.
    z_lo_m, z_hi_m : float, optional
        Height range in metres (world z); a cell counts when its centre lies in it. ``None``
        means the bottom / top of the window (the whole span, as for the global map).
    occ_min : float, optional
        Occupancy threshold; defaults to the map's ``occ_min`` (config ``grid.occ_min``).

    Returns
    -------
    ColumnElevation
        Arrays of shape (bx, by).

    Examples
    --------
    >>> import dataclasses
    >>> from aigtool.config import Config
    >>> from aigtool.grid.basemap import BaseMap
    >>> grid = dataclasses.replace(Config().grid, size_xy_m=1.0, height_span_m=0.5,
    ...                            height_below_m=0.3, z_scroll_step_m=0.1)
    >>> bmap = BaseMap(grid)
    >>> s = bmap.slot(0, 0, 5)
    >>> with bmap.edit() as cells:
    ...     cells["occ"][s], cells["cred"][s] = 0.9, 0.7
    >>> col = column_elevation(bmap, 0, 0, 1, 2)
    >>> col.elevation_m.round(3).tolist(), col.credibility.round(3).tolist()
    ([[0.055, nan]], [[0.7, 0.0]])
    """
    for name, v in (("gx0", gx0), ("gy0", gy0), ("bx", bx), ("by", by)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name} must be an int cell index or count, got {type(v).__name__}")
    if bx < 0 or by < 0:
        raise ValueError(f"block size must be >= 0, got ({bx}, {by})")
    window = bmap.window
    ox, oy, oz = window.origin_index
    nz = window.shape[2]
    rz = window.resolution_m[2]
    gz_lo, gz_hi = oz, oz + nz - 1
    if z_lo_m is not None or z_hi_m is not None:
        lo = oz * rz if z_lo_m is None else float(z_lo_m)
        hi = (oz + nz) * rz if z_hi_m is None else float(z_hi_m)
        gz_lo, gz_hi = z_range_cells(lo, hi, rz)
    thr = bmap.occ_min if occ_min is None else float(occ_min)
    out_h = np.empty((int(bx), int(by)), dtype=np.float64)
    out_c = np.empty((int(bx), int(by)), dtype=np.float64)
    out_t = np.empty((int(bx), int(by)), dtype=np.int64)
    store = bmap.blocks
    _elevation_kernel(store.cells, store.table, store.bgeom, store.times, window.geom(),
                      float(rz), int(gx0), int(gy0), int(gz_lo), int(gz_hi), float(thr), out_h,
                      out_c, out_t)
    return ColumnElevation(out_h, out_c, out_t, int(gx0), int(gy0))
