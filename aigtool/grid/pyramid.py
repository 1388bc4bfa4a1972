"""Merging 2D maps into coarser ones (paper III-B, last paragraph): 2 x 2 cells -> 1, repeated.

A merged cell covers the 2 x 2 cells ``(2i, 2j) .. (2i + 1, 2j + 1)`` of the finer level, in
unbounded cell indices, so levels of different maps (or tiles) line up: level-k cell ``g`` covers
level-0 cells ``[g * 2**k, (g + 1) * 2**k)``. Its elevation is the maximum of the defined heights
(NaN if none is defined) and its credibility the mean of the four, an undefined cell (NaN
elevation) counting as 0 -- a block with one surveyed cell is not as credible as a fully
surveyed one. Cells outside the input raster count as undefined. With times, a merged cell
carries the newest time of the four (``T_NEVER_NS`` if none has one).

:func:`raster_pyramid` and :func:`map_pyramid` build the coarser levels of a
:class:`~aigtool.grid.globalmap.Raster` and of the global map (overlaid with the base map's
window, as :func:`~aigtool.grid.globalmap.combined_raster` does): the paper's "merging some of
these maps can generate even bigger maps (with smaller resolution)", for an export to call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from aigtool.grid.cells import T_NEVER_NS, CellGrid
from aigtool.grid.globalmap import GlobalMap, Raster, combined_raster

__all__ = ["Level", "map_pyramid", "merge2x2", "pyramid", "raster_pyramid"]


@dataclass(frozen=True)
class Level:
    """One level of a map pyramid.

    Attributes
    ----------
    elevation_m : ndarray, shape (bx, by), float32
        Heights in metres (world z), NaN = undefined; indexed [x, y].
    credibility : ndarray, shape (bx, by), float32
        Credibility in [0, 1].
    gx0, gy0 : int
        Cell index (at this level) of element [0, 0].
    resolution_m : float
        Cell side at this level, metres.
    t_ns : ndarray, shape (bx, by), int64, or None
        Newest time (ns) of the level-0 cells each cell covers, ``T_NEVER_NS`` where none;
        None when the input had no times.
    """

    elevation_m: npt.NDArray[np.float32]
    credibility: npt.NDArray[np.float32]
    gx0: int
    gy0: int
    resolution_m: float
    t_ns: npt.NDArray[np.int64] | None = None


def merge2x2(elevation_m: npt.ArrayLike, credibility: npt.ArrayLike, *, gx0: int = 0,
             gy0: int = 0, resolution_m: float = 1.0, t_ns: npt.ArrayLike | None = None
             ) -> Level:
    """Return the map with 2 x 2 blocks of cells merged into one cell of twice the size.

    Parameters
    ----------
    elevation_m : array_like, shape (bx, by), float
        Elevations in metres, NaN = undefined, indexed [x, y].
    credibility : array_like, shape (bx, by), float
        Credibilities in [0, 1].
    gx0, gy0 : int
        Cell index of element [0, 0]; blocks are aligned to even cell indices, so an odd origin
        pads one undefined row/column in front.
    resolution_m : float
        Cell side of the input, metres.
    t_ns : array_like of int64, shape (bx, by), optional
        Time of each cell (``T_NEVER_NS`` = none); merged as the newest of the four.

    Returns
    -------
    Level
        float32 layers of shape (ceil over the aligned blocks), origin ``(floor(gx0 / 2),
        floor(gy0 / 2))`` and resolution ``2 * resolution_m``.

    Examples
    --------
    >>> lv = merge2x2([[0.1, np.nan], [0.3, 0.2]], [[0.8, 0.0], [0.4, 0.4]], resolution_m=0.05)
    >>> lv.elevation_m.tolist(), lv.credibility.tolist(), lv.resolution_m
    ([[0.30000001192092896]], [[0.4000000059604645]], 0.1)
    """
    elev = np.asarray(elevation_m, dtype=np.float64)
    cred = np.asarray(credibility, dtype=np.float64)
    if elev.ndim != 2 or cred.shape != elev.shape:
        raise ValueError(f"elevation_m and credibility must be 2D of one shape, got "
                         f"{elev.shape} and {cred.shape}")
    ox, oy = int(gx0) // 2, int(gy0) // 2
    px, py = int(gx0) - 2 * ox, int(gy0) - 2 * oy  # 0 or 1 padding cells in front
    bx, by = elev.shape
    mx, my = (px + bx + 1) // 2, (py + by + 1) // 2
    e = np.full((2 * mx, 2 * my), np.nan)
    c = np.zeros((2 * mx, 2 * my))
    e[px:px + bx, py:py + by] = elev
    c[px:px + bx, py:py + by] = cred
    defined = np.isfinite(e)
    c = np.where(defined, c, 0.0)
    e4 = np.where(defined, e, -np.inf).reshape(mx, 2, my, 2)
    top = e4.max(axis=(1, 3))
    out_e = np.where(np.isneginf(top), np.nan, top).astype(np.float32)
    out_c = (c.reshape(mx, 2, my, 2).sum(axis=(1, 3)) / 4.0).astype(np.float32)
    out_t = None
    if t_ns is not None:
        t_in = np.asarray(t_ns, dtype=np.int64)
        if t_in.shape != elev.shape:
            raise ValueError(f"t_ns must have shape {elev.shape}, got {t_in.shape}")
        t = np.full((2 * mx, 2 * my), T_NEVER_NS, dtype=np.int64)
        t[px:px + bx, py:py + by] = t_in
        out_t = t.reshape(mx, 2, my, 2).max(axis=(1, 3))
    return Level(out_e, out_c, ox, oy, 2.0 * float(resolution_m), out_t)


def pyramid(elevation_m: npt.ArrayLike, credibility: npt.ArrayLike, *, levels: int | None = None,
            gx0: int = 0, gy0: int = 0, resolution_m: float = 1.0,
            t_ns: npt.ArrayLike | None = None) -> list[Level]:
    """Return the pyramid of a 2D map: the map itself, then repeated 2 x 2 merges.

    Parameters
    ----------
    elevation_m, credibility, gx0, gy0, resolution_m, t_ns
        As for :func:`merge2x2` (level 0).
    levels : int, optional
        Number of merges; by default merge until one cell is left (or, for a map straddling
        cell index 0, until the size stops shrinking: the blocks of cells -1 and 0 never meet).

    Returns
    -------
    list of Level
        ``levels + 1`` levels, finest first.
    """
    e = np.asarray(elevation_m, dtype=np.float32)
    c = np.asarray(credibility, dtype=np.float32)
    if e.ndim != 2 or c.shape != e.shape:
        raise ValueError(f"elevation_m and credibility must be 2D of one shape, got "
                         f"{e.shape} and {c.shape}")
    if levels is not None and levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    t = None if t_ns is None else np.array(t_ns, dtype=np.int64)
    if t is not None and t.shape != e.shape:
        raise ValueError(f"t_ns must have shape {e.shape}, got {t.shape}")
    out = [Level(e.copy(), c.copy(), int(gx0), int(gy0), float(resolution_m), t)]
    while levels is None or len(out) <= levels:
        last = out[-1]
        if levels is None and (max(last.elevation_m.shape) <= 1
                               or min(last.elevation_m.shape) == 0):
            break
        nxt = merge2x2(last.elevation_m, last.credibility, gx0=last.gx0, gy0=last.gy0,
                       resolution_m=last.resolution_m, t_ns=last.t_ns)
        if levels is None and nxt.elevation_m.shape == last.elevation_m.shape:
            # Cells -1 and 0 never share a block (blocks align to even indices), so a map
            # straddling index 0 stops at 2 cells along that axis.
            break
        out.append(nxt)
    return out


def raster_pyramid(raster: Raster, *, levels: int | None = None) -> list[Level]:
    """Return the pyramid of a 2D raster: the raster itself, then repeated 2 x 2 merges.

    Parameters
    ----------
    raster : Raster
        Elevation, credibility and times of cells ``[gx0, gx0 + bx) x [gy0, gy0 + by)``.
    levels : int, optional
        Number of merges, as for :func:`pyramid`.

    Returns
    -------
    list of Level
        Finest first; every level carries times. Level k has cells of ``2**k`` times the
        raster's resolution, aligned to the unbounded cell indices (so the levels of two
        rasters of one map line up).

    Examples
    --------
    >>> from aigtool.grid.globalmap import GlobalMap
    >>> g = GlobalMap(0.05, tile_cells=8)
    >>> g.merge(0, 0, np.full((4, 4), 0.2), np.full((4, 4), 0.9), 7)
    16
    >>> [lv.elevation_m.shape for lv in raster_pyramid(g.raster(0, 0, 4, 4))]
    [(4, 4), (2, 2), (1, 1)]
    """
    return pyramid(raster.elevation_m, raster.credibility, levels=levels, gx0=raster.gx0,
                   gy0=raster.gy0, resolution_m=raster.resolution_m, t_ns=raster.t_ns)


def map_pyramid(global_map: GlobalMap, base_map: CellGrid | None = None, *,
                levels: int | None = None, box: tuple[int, int, int, int] | None = None
                ) -> list[Level]:
    """Return the coarser levels of the global map, finest (the map's own cells) first.

    Level 0 is :func:`~aigtool.grid.globalmap.combined_raster` of the maps (the global map with
    the base map's window overlaid, freshest data winning); each further level merges 2 x 2
    cells of the one before. Neither map is modified.

    Parameters
    ----------
    global_map : GlobalMap
        The global map.
    base_map : CellGrid, optional
        The current base map, overlaid as in ``combined_raster``.
    levels : int, optional
        Number of merges, as for :func:`pyramid`.
    box : (gx0, gy0, gx1, gy1), optional
        Half-open cell box of level 0; default the bounding box of the maps' data.
    """
    return raster_pyramid(combined_raster(global_map, base_map, box=box), levels=levels)
