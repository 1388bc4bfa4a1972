"""Geometry on the map's grid: the walked corridor, the survey's edges, sampling a raster.

Cell (gx, gy) covers x in [gx * res, (gx + 1) * res) and y likewise; arrays are indexed [x, y]
from the cell (gx0, gy0) of element [0, 0]. World coordinates are metres in ``odom``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from aigtool.report.metrics.sections import DEFAULT_EDGE_M

__all__ = ["corridor_mask", "distance_to_edges", "edge_points", "sample_raster"]

F64 = npt.NDArray[np.float64]


def _densify(path_xy_m: F64, step_m: float) -> F64:
    """Return the polyline with extra points so that no two neighbours are over `step_m` apart."""
    if len(path_xy_m) < 2:
        return path_xy_m.reshape(-1, 2)
    seg = np.diff(path_xy_m, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step_m)).astype(np.int64)
    parts = [path_xy_m[:1]]
    for k in np.unique(n).tolist():
        sel = np.flatnonzero(n == k)
        f = (np.arange(1, k + 1) / k)[None, :, None]
        parts.append((path_xy_m[sel][:, None, :] + f * seg[sel][:, None, :]).reshape(-1, 2))
    return np.concatenate(parts)


def _cell_centres(gx0: int, gy0: int, shape: tuple[int, int], res: float) -> F64:
    ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return np.stack([(gx0 + ix + 0.5) * res, (gy0 + iy + 0.5) * res], axis=-1)


def corridor_mask(path_xy_m: npt.ArrayLike, gx0: int, gy0: int, shape: tuple[int, int],
                  resolution_m: float, corridor_m: float) -> npt.NDArray[np.bool_]:
    """Return the mask (bx, by) of cells whose centre is within `corridor_m` of the path.

    The path (M, 2), world x, y in metres, is a polyline; it is sampled every quarter cell,
    so the distance is exact to within an eighth of a cell.
    """
    from scipy.spatial import cKDTree

    path = np.asarray(path_xy_m, dtype=np.float64).reshape(-1, 2)
    path = path[np.isfinite(path).all(axis=1)]
    if len(path) == 0 or shape[0] == 0 or shape[1] == 0:
        return np.zeros(shape, dtype=np.bool_)
    dense = _densify(path, resolution_m / 4.0)
    centres = _cell_centres(gx0, gy0, shape, resolution_m).reshape(-1, 2)
    dist, _ = cKDTree(dense).query(centres, k=1, distance_upper_bound=corridor_m * 1.0001)
    return (dist <= corridor_m).reshape(shape)


def edge_points(survey_z_m: npt.ArrayLike, gx0: int, gy0: int, resolution_m: float,
                edge_m: float = DEFAULT_EDGE_M) -> F64:
    """Return the midpoints (E, 2) of the cell sides across which the survey jumps > `edge_m`.

    Parameters
    ----------
    survey_z_m : array_like, shape (bx, by), float
        Survey raster (NaN = no data; a side with NaN on either side is no edge).
    gx0, gy0 : int
        Cell index of element [0, 0].
    resolution_m : float
        Cell side in metres.
    edge_m : float
        Height jump that makes an edge, metres.

    Returns
    -------
    ndarray, shape (E, 2), float64
        World x, y in metres, x-sides first then y-sides, each in index order.

    Examples
    --------
    A 10 cm step between the first and the second column of 0.5 m cells:

    >>> import numpy as np
    >>> z = np.array([[0.0, 0.0], [0.1, 0.1]])
    >>> edge_points(z, 0, 0, 0.5).tolist()
    [[0.5, 0.25], [0.5, 0.75]]
    """
    z = np.asarray(survey_z_m, dtype=np.float64)
    res = resolution_m
    with np.errstate(invalid="ignore"):
        jx = np.abs(np.diff(z, axis=0)) > edge_m  # between [i, j] and [i + 1, j]
        jy = np.abs(np.diff(z, axis=1)) > edge_m
    ix, iy = np.nonzero(jx)
    px = np.stack([(gx0 + ix + 1.0) * res, (gy0 + iy + 0.5) * res], axis=1)
    ix, iy = np.nonzero(jy)
    py = np.stack([(gx0 + ix + 0.5) * res, (gy0 + iy + 1.0) * res], axis=1)
    return np.concatenate([px, py]).reshape(-1, 2)


def distance_to_edges(points_xy_m: npt.ArrayLike, edges_xy_m: npt.ArrayLike) -> F64:
    """Return the distance (N,) in metres of each point to the nearest edge point; inf if none.

    NaN points give NaN.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    edges = np.asarray(edges_xy_m, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(pts), np.nan)
    ok = np.isfinite(pts).all(axis=1)
    if len(edges) == 0:
        out[ok] = np.inf
        return out
    dist, _ = cKDTree(edges).query(pts[ok], k=1)
    out[ok] = dist
    return out


def sample_raster(raster: npt.ArrayLike, gx0: int, gy0: int, resolution_m: float,
                  points_xy_m: npt.ArrayLike) -> F64:
    """Return the raster value (N,) of the cell holding each point; NaN outside or for NaN.

    Examples
    --------
    >>> import numpy as np
    >>> r = np.array([[1.0, 2.0], [3.0, 4.0]])  # cells (0, 0) .. (1, 1) of 0.5 m
    >>> sample_raster(r, 0, 0, 0.5, [[0.6, 0.1], [0.2, 0.9], [5.0, 5.0]]).tolist()
    [3.0, 2.0, nan]
    """
    r = np.asarray(raster, dtype=np.float64)
    pts = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(pts), np.nan)
    ok = np.isfinite(pts).all(axis=1)
    g = np.floor(pts[ok] / resolution_m).astype(np.int64)
    ix, iy = g[:, 0] - gx0, g[:, 1] - gy0
    inside = (ix >= 0) & (ix < r.shape[0]) & (iy >= 0) & (iy < r.shape[1])
    vals = np.full(len(g), np.nan)
    vals[inside] = r[ix[inside], iy[inside]]
    out[ok] = vals
    return out
