"""Map metrics: the build's combined 2D map against the survey rasterised into the same cells.

The definitions are in docs/metrics.md and in :mod:`aigtool.report.metrics`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.report.metrics.geometry import corridor_mask
from aigtool.report.metrics.inputs import MapGrid
from aigtool.report.metrics.sections import (
    DEFAULT_CORRIDOR_M,
    DEFAULT_OBSTACLE_M,
    CellCounts,
    CredibilityBin,
    MapReport,
)

__all__ = ["map_metrics"]

F64 = npt.NDArray[np.float64]


def _stat(values: F64, fn: Any) -> float | None:
    return float(fn(values)) if values.size else None


def _credibility_bins(cred: F64, abs_err: F64, cred_min: float) -> list[CredibilityBin]:
    """Return |error| per credibility bin: tenths of [0, 1], split at `cred_min` too."""
    edges = np.unique(np.r_[np.linspace(0.0, 1.0, 11), cred_min])
    bins: list[CredibilityBin] = []
    which = np.clip(np.searchsorted(edges, cred, side="right") - 1, 0, len(edges) - 2)
    for b in range(len(edges) - 1):
        sel = which == b
        if not sel.any():
            continue
        v = abs_err[sel]
        bins.append(CredibilityBin(cred_lo=float(edges[b]), cred_hi=float(edges[b + 1]),
                                   cells=int(sel.sum()), mae_m=float(v.mean()),
                                   p95_m=float(np.percentile(v, 95)),
                                   classified=bool(edges[b] >= cred_min)))
    return bins


def map_metrics(grid: MapGrid, survey_z_m: npt.ArrayLike, *,
                path_xy_m: npt.ArrayLike | None, corridor_m: float = DEFAULT_CORRIDOR_M,
                obstacle_m: float = DEFAULT_OBSTACLE_M) -> MapReport:
    """Return the map metrics of `grid` against the survey raster (docs/metrics.md).

    Parameters
    ----------
    grid : MapGrid
        The build's combined map on a box.
    survey_z_m : array_like, shape like ``grid.elevation_m``, float
        The survey rasterised on the same box (NaN = no data).
    path_xy_m : array_like, shape (M, 2), optional
        The robot's path, world x, y in metres; without it coverage is None.
    corridor_m, obstacle_m : float
        Corridor half-width and false-obstacle threshold, metres.

    Returns
    -------
    MapReport
        JSON-able: ``elevation_mae_m``, ``elevation_rmse_m``, ``elevation_p95_m``,
        ``elevation_bias_m``, ``elevation_max_abs_m``, ``coverage``, ``unclassified_fraction``,
        ``false_obstacle_rate``, ``credibility_bins`` (list), ``spearman_rho``,
        ``spearman_p``, ``cells`` (counts). Values are None where no cell qualifies.

    Examples
    --------
    A flat survey, and a map 4 cm too high along one row of a 4 x 4 box:

    >>> import numpy as np
    >>> elev = np.zeros((4, 4)); elev[0, :] = 0.04
    >>> grid = MapGrid(elev, np.ones((4, 4)), 0, 0, 0.05, 0.25)
    >>> m = map_metrics(grid, np.zeros((4, 4)), path_xy_m=None)
    >>> round(m["elevation_mae_m"], 3), m["false_obstacle_rate"], m["coverage"]
    (0.01, 0.25, None)
    """
    from scipy.stats import spearmanr

    survey = np.asarray(survey_z_m, dtype=np.float64)
    if survey.shape != grid.elevation_m.shape:
        raise ValueError(f"survey_z_m must have the map's shape {grid.elevation_m.shape}, got "
                         f"{survey.shape}")
    defined = np.isfinite(grid.elevation_m)
    classified = grid.classified
    surveyed = np.isfinite(survey)
    compared = classified & surveyed
    err = grid.elevation_m - survey
    e = err[compared]
    ae = np.abs(e)
    coverage = None
    corridor_cells = 0
    if path_xy_m is not None:
        corridor = corridor_mask(path_xy_m, grid.gx0, grid.gy0, grid.elevation_m.shape,
                                 grid.resolution_m, corridor_m) & surveyed
        corridor_cells = int(corridor.sum())
        coverage = float((corridor & classified).sum() / corridor_cells) \
            if corridor_cells else None
    # error against credibility, over every defined and surveyed cell
    both = defined & surveyed
    cred, abs_err = grid.credibility[both], np.abs(err[both])
    rho = p_value = None
    if cred.size >= 3 and np.ptp(cred) > 0 and np.ptp(abs_err) > 0:
        res = spearmanr(cred, abs_err)
        rho, p_value = float(res.statistic), float(res.pvalue)
    return MapReport(
        elevation_mae_m=_stat(ae, np.mean),
        elevation_rmse_m=_stat(e, lambda v: np.sqrt(np.mean(v * v))),
        elevation_p95_m=_stat(ae, lambda v: np.percentile(v, 95)),
        elevation_bias_m=_stat(e, np.mean),
        elevation_max_abs_m=_stat(ae, np.max),
        unclassified_fraction=float((defined & ~classified).sum() / defined.sum())
        if defined.any() else None,
        false_obstacle_rate=float((e > obstacle_m).sum() / e.size) if e.size else None,
        coverage=coverage,
        credibility_bins=_credibility_bins(cred, abs_err, grid.cred_min),
        spearman_rho=rho, spearman_p=p_value,
        cells=CellCounts(defined=int(defined.sum()), classified=int(classified.sum()),
                         surveyed=int(surveyed.sum()), compared=int(compared.sum()),
                         false_obstacle=int((e > obstacle_m).sum()), corridor=corridor_cells))
