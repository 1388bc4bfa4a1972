"""Foothold metrics: each chosen foothold judged by the surveyed ground where the foot comes down.

The definitions are in docs/metrics.md and in :mod:`aigtool.report.metrics`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from aigtool.config import LEG_NAMES
from aigtool.report.metrics.geometry import distance_to_edges, edge_points, sample_raster
from aigtool.report.metrics.inputs import Decisions, FootFrame
from aigtool.report.metrics.sections import (
    DEFAULT_EDGE_M,
    DEFAULT_TOLERANCE_M,
    OUTCOMES,
    EdgeDistance,
    FootholdReport,
    OutcomeGroup,
)

__all__ = ["classify_footholds", "foothold_metrics"]

F64 = npt.NDArray[np.float64]


def _where_judged(dec: Decisions, frame: FootFrame | None) -> tuple[F64, F64, F64, F64]:
    """Return the chosen x, y and expected z, the nominal x, y and the lifting foot's z.

    In the map frame (`frame` None) these are the decision's own values; in the foot frame
    (:class:`FootFrame`) a decision without a foot-frame position keeps its map-frame ones.
    """
    chosen_xy, chosen_z = dec.chosen_m[:, :2], dec.chosen_m[:, 2]
    nominal_xy, lift_z = dec.nominal_m[:, :2], dec.nominal_m[:, 2]
    if frame is None:
        return chosen_xy, chosen_z, nominal_xy, lift_z
    ok: npt.NDArray[np.bool_] = np.asarray(np.isfinite(frame.target_m).all(axis=1))
    return (np.where(ok[:, None], frame.target_m[:, :2], chosen_xy),
            np.where(ok, frame.target_m[:, 2], chosen_z),
            np.where(ok[:, None], frame.nominal_xy_m, nominal_xy),
            np.where(ok, frame.lift_z_m, lift_z))


def classify_footholds(dec: Decisions, survey_z_m: npt.ArrayLike, gx0: int, gy0: int,
                       resolution_m: float, tolerance_m: float = DEFAULT_TOLERANCE_M, *,
                       frame: FootFrame | None = None) -> tuple[npt.NDArray[np.str_], F64]:
    """Return each decision's outcome and ``dz = survey - expected z`` (metres, NaN if unjudged).

    Map frame (`frame` None): the survey height in the chosen cell against ``chosen_z``. Foot
    frame: the survey height where the foot truly comes down against the height it expects
    there (:class:`FootFrame`). Outcomes (N,): "expected", "collision", "early", "none" (no
    foothold chosen) or "unsurveyed" (no survey height there).
    """
    if not (math.isfinite(tolerance_m) and tolerance_m >= 0):
        raise ValueError(f"tolerance_m must be >= 0, got {tolerance_m!r}")
    xy, expected_z, _, _ = _where_judged(dec, frame)
    surveyed = sample_raster(survey_z_m, gx0, gy0, resolution_m, xy)
    dz = surveyed - expected_z
    out = np.full(len(dec), "unsurveyed", dtype="<U10")
    out[~dec.chosen] = "none"
    judged = dec.chosen & np.isfinite(dz)
    out[judged & (np.abs(dz) <= tolerance_m)] = "expected"
    out[judged & (dz > tolerance_m)] = "collision"
    out[judged & (dz < -tolerance_m)] = "early"
    return out, np.where(judged, dz, np.nan)


def _median(v: F64) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def _within_cell(d: F64, resolution_m: float) -> float | None:
    ok = np.isfinite(d)
    return float((d[ok] < resolution_m).mean()) if ok.any() else None


def _group(outcome: npt.NDArray[np.str_], scan_request: npt.NDArray[np.bool_], dz: F64,
           d_chosen: F64, d_nominal: F64, resolution_m: float) -> OutcomeGroup:
    """Return the figures of one group of decisions (the arrays hold only its decisions)."""
    judged = int(np.isin(outcome, ("expected", "collision", "early")).sum())
    n = {name: int((outcome == name).sum()) for name in OUTCOMES}
    count = int(len(outcome))
    return OutcomeGroup(
        count=count, judged=judged,
        expected=n["expected"] / judged if judged else None, expected_n=n["expected"],
        collision=n["collision"] / judged if judged else None, collision_n=n["collision"],
        early=n["early"] / judged if judged else None, early_n=n["early"],
        none=n["none"], unsurveyed=n["unsurveyed"],
        scan_request_share=float(scan_request.sum() / count) if count else None,
        edge_distance=EdgeDistance(
            chosen_median_m=_median(d_chosen), nominal_median_m=_median(d_nominal),
            chosen_within_cell=_within_cell(d_chosen, resolution_m),
            nominal_within_cell=_within_cell(d_nominal, resolution_m)),
        mean_dz_m=float(np.nanmean(dz)) if np.isfinite(dz).any() else None)


def foothold_metrics(dec: Decisions, survey_z_m: npt.ArrayLike, gx0: int, gy0: int,
                     resolution_m: float, *, tolerance_m: float = DEFAULT_TOLERANCE_M,
                     edge_m: float = DEFAULT_EDGE_M,
                     frame: FootFrame | None = None) -> FootholdReport:
    """Return the foothold metrics, overall, per leg and per step kind (docs/metrics.md).

    Returns
    -------
    FootholdReport
        JSON-able. Top level: ``count`` (decisions), ``judged``, ``expected``, ``collision``,
        ``early`` (fractions of the judged, None if none), their ``*_n`` counts, ``none``,
        ``unsurveyed``, ``scan_request_share``, ``edge_distance`` (medians in metres of the
        chosen and nominal footholds, and the shares within one cell of an edge),
        ``mean_dz_m``, ``per_leg`` {leg: same keys} and ``steps`` {"up", "down", "level"}.
        All judged in the map frame, or with `frame` in the foot frame (:class:`FootFrame`);
        ``frame`` says which.
    """
    outcome, dz = classify_footholds(dec, survey_z_m, gx0, gy0, resolution_m, tolerance_m,
                                     frame=frame)
    chosen_xy, _, nominal_xy, lift_z = _where_judged(dec, frame)
    edges = edge_points(survey_z_m, gx0, gy0, resolution_m, edge_m)
    d_chosen = distance_to_edges(chosen_xy, edges)
    d_nominal = distance_to_edges(nominal_xy, edges)
    z_at_chosen = sample_raster(survey_z_m, gx0, gy0, resolution_m, chosen_xy)
    rise = z_at_chosen - lift_z
    kind = np.full(len(dec), "", dtype="<U5")
    with np.errstate(invalid="ignore"):
        kind[rise > edge_m] = "up"
        kind[rise < -edge_m] = "down"
        kind[np.abs(rise) <= edge_m] = "level"

    def group(sel: npt.NDArray[np.bool_]) -> OutcomeGroup:
        return _group(outcome[sel], dec.scan_request[sel], dz[sel], d_chosen[sel],
                      d_nominal[sel], resolution_m)

    every = np.ones(len(dec), dtype=np.bool_)
    return FootholdReport(  # type: ignore[typeddict-item]  # OutcomeGroup's keys, then these
        **group(every), frame="map" if frame is None else "foot",
        tolerance_m=float(tolerance_m), edge_m=float(edge_m), edges=int(len(edges)),
        per_leg={leg: group(dec.leg == leg) for leg in LEG_NAMES if (dec.leg == leg).any()},
        steps={k: group(kind == k) for k in ("up", "down", "level")})
