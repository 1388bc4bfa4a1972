"""Alg. 1 for one foot: the foot environment map L around a nominal position P_v.

L is a square grid of ``n x n`` cells of side ``cell_m`` centred on P_v (``n = map_size_m /
cell_m`` rounded; 0.35 m of 5 cm cells gives 7 x 7). Cell ``[i, j]`` covers world x in
``[x0 + i * cell_m, x0 + (i + 1) * cell_m)`` and y likewise, with ``(x0, y0) = P_v - n * cell_m /
2`` its minimum corner (``origin_xy_m``); arrays are indexed ``[i, j]`` = ``[x, y]`` like the
grid. Each cell takes the base-map column under its centre: the highest cell with
``occ >= occ_min`` whose centre lies in the reachable height range ``[z_foot - reach_down_m,
z_foot + reach_up_m]`` (:func:`aigtool.grid.elevation.column_elevation`), and that cell's
credibility. A column outside the base map's window falls back to the global map's surface,
kept only when it lies inside the reachable range (the global map holds only the top surface,
so a column whose top is out of reach is undefined). Undefined cells: height NaN, cred 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.globalmap import GlobalMap

__all__ = ["FootMap", "cell_centres_xy_m", "foot_map", "foot_map_cells"]

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FootMap:
    """A foot environment map L (Alg. 1): heights and credibilities around P_v.

    Attributes
    ----------
    elevation_m : ndarray, shape (n, n), float64
        Surface height (world z, metres) of each cell; NaN = undefined.
    credibility : ndarray, shape (n, n), float64
        Credibility in [0, 1] of each cell; 0 where undefined.
    origin_xy_m : ndarray, shape (2,), float64
        World x, y (metres) of the minimum corner of cell [0, 0].
    cell_m : float
        Cell side in metres.
    z_range_m : (float, float)
        The reachable height range ``(z_lo, z_hi)`` the cells were searched in.
    """

    elevation_m: F64
    credibility: F64
    origin_xy_m: F64
    cell_m: float
    z_range_m: tuple[float, float]

    @property
    def n(self) -> int:
        """Return the number of cells along one side."""
        return int(self.elevation_m.shape[0])

    @property
    def defined(self) -> npt.NDArray[np.bool_]:
        """Return the (n, n) mask of cells with a defined height."""
        return np.isfinite(self.elevation_m)

    @property
    def centres_xy_m(self) -> F64:
        """Return the (n, n, 2) world x, y (metres) of every cell centre."""
        return cell_centres_xy_m(self.origin_xy_m, self.n, self.cell_m)


def foot_map_cells(map_size_m: float, cell_m: float) -> int:
    """Return the number of cells along a side of a foot map of `map_size_m` in `cell_m` cells.

    Raises
    ------
    ValueError
        The sizes are not positive or the map is smaller than one cell.
    """
    if not (math.isfinite(map_size_m) and math.isfinite(cell_m) and cell_m > 0):
        raise ValueError(f"cell_m must be > 0 and finite, got {cell_m!r}")
    n = round(map_size_m / cell_m)
    if n < 1:
        raise ValueError(f"map_size_m = {map_size_m} m is smaller than one {cell_m} m cell")
    return int(n)


def cell_centres_xy_m(origin_xy_m: npt.ArrayLike, n: int, cell_m: float) -> F64:
    """Return the (n, n, 2) world x, y (metres) of the cell centres of an n x n map.

    Element ``[i, j]`` is ``origin_xy_m + ((i + 0.5) * cell_m, (j + 0.5) * cell_m)``.
    """
    o = np.asarray(origin_xy_m, dtype=np.float64)
    k = (np.arange(n, dtype=np.float64) + 0.5) * cell_m
    out = np.empty((n, n, 2))
    out[..., 0] = (o[0] + k)[:, None]
    out[..., 1] = (o[1] + k)[None, :]
    return out


def foot_map(base_map: BaseMap | None, global_map: GlobalMap | None, center_xy_m: npt.ArrayLike,
             foot_z_m: float, *, map_size_m: float, cell_m: float, reach_up_m: float,
             reach_down_m: float) -> FootMap:
    """Return the foot environment map L around `center_xy_m` (Alg. 1 with the reach range).

    Parameters
    ----------
    base_map : BaseMap or None
        The 3D base map as it stands (read only); None = nothing mapped yet.
    global_map : GlobalMap or None
        Fallback for columns outside the base map's window.
    center_xy_m : (float, float)
        P_v, world x, y in metres.
    foot_z_m : float
        The lifting foot's height (world z, metres): the reach range is relative to it.
    map_size_m, cell_m : float
        Side of L and of its cells, metres (config ``footholds.map_size_m`` / ``cell_m``).
    reach_up_m, reach_down_m : float
        How far above / below `foot_z_m` a cell may lie (config ``footholds.reach_*``), >= 0.

    Returns
    -------
    FootMap
        Of ``n x n`` cells, ``n = foot_map_cells(map_size_m, cell_m)``.
    """
    n = foot_map_cells(map_size_m, cell_m)
    c = np.asarray(center_xy_m, dtype=np.float64)
    if c.shape != (2,) or not np.isfinite(c).all():
        raise ValueError(f"center_xy_m must be 2 finite coordinates, got {center_xy_m!r}")
    if not (math.isfinite(foot_z_m) and reach_up_m >= 0 and reach_down_m >= 0):
        raise ValueError(f"foot_z_m must be finite and reach_up_m, reach_down_m >= 0, got "
                         f"{foot_z_m!r}, {reach_up_m!r}, {reach_down_m!r}")
    z_lo, z_hi = float(foot_z_m) - float(reach_down_m), float(foot_z_m) + float(reach_up_m)
    origin = c - n * cell_m / 2.0
    elev = np.full((n, n), np.nan)
    cred = np.zeros((n, n))
    ref = base_map if base_map is not None else global_map
    if ref is None:
        return FootMap(elev, cred, origin, float(cell_m), (z_lo, z_hi))
    res = float(base_map.resolution_m[0]) if base_map is not None else \
        float(global_map.resolution_m)  # type: ignore[union-attr]
    centres = cell_centres_xy_m(origin, n, cell_m)
    gx = np.floor(centres[..., 0] / res).astype(np.int64)
    gy = np.floor(centres[..., 1] / res).astype(np.int64)
    gx0, gy0 = int(gx.min()), int(gy.min())
    bx, by = int(gx.max()) - gx0 + 1, int(gy.max()) - gy0 + 1
    ix, iy = gx - gx0, gy - gy0
    inside = np.zeros((n, n), dtype=np.bool_)
    if base_map is not None:
        col = base_map.elevation(gx0, gy0, bx, by, z_lo_m=z_lo, z_hi_m=z_hi)
        elev = col.elevation_m[ix, iy].astype(np.float64)
        cred = col.credibility[ix, iy].astype(np.float64)
        ox, oy, _ = base_map.origin_index
        nx, ny, _ = base_map.shape
        inside = (gx >= ox) & (gx < ox + nx) & (gy >= oy) & (gy < oy + ny)
    if global_map is not None and not inside.all():
        r = global_map.raster(gx0, gy0, bx, by)
        g_elev = r.elevation_m[ix, iy].astype(np.float64)
        g_cred = r.credibility[ix, iy].astype(np.float64)
        use = ~inside & np.isfinite(g_elev) & (g_elev >= z_lo) & (g_elev <= z_hi)
        elev = np.where(use, g_elev, np.where(inside, elev, np.nan))
        cred = np.where(use, g_cred, np.where(inside, cred, 0.0))
    cred = np.where(np.isfinite(elev), cred, 0.0)
    return FootMap(elev, cred, origin, float(cell_m), (z_lo, z_hi))
