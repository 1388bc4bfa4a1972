"""The report of `aigtool metrics` as JSON, as a table, and as a picture of the error map."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from aigtool.report.metrics.run import MetricsResult
from aigtool.report.metrics.sections import OUTCOMES

__all__ = ["ERROR_CMAP", "ERROR_RANGE_M", "OUTCOME_STYLE", "format_table", "to_json",
           "write_metrics_png"]


def _clean(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return round(f, 6) if math.isfinite(f) else None
    return value


def to_json(report: Mapping[str, Any]) -> str:
    """Return the report as one JSON object (sorted keys, floats to 6 decimals, NaN/inf null).

    Examples
    --------
    >>> print(to_json({"b": float("nan"), "a": 1 / 3}))
    {
      "a": 0.333333,
      "b": null
    }
    """
    return json.dumps(_clean(report), indent=2, sort_keys=True, allow_nan=False)


def _cm(v: float | None, signed: bool = False) -> str:
    if v is None:
        return "-"
    return f"{v * 100:+.2f}" if signed else f"{v * 100:.2f}"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{v * 100:.1f} %"


def format_table(report: Mapping[str, Any]) -> str:
    """Return the human-readable table of a :func:`compute_metrics` report."""
    s, b, p, c = report["survey"], report["build"], report["parameters"], report["cells"]
    lines = [f"survey        {s['path']} ({s['kind']}, {s['points']} points; {s['units']})",
             f"build         {b['path']} (cells {b['resolution_m']} m, cred_min {b['cred_min']})",
             f"cells         {c['defined']} defined, {c['classified']} classified, "
             f"{c['surveyed']} surveyed, {c['compared']} compared",
             f"elevation     MAE {_cm(report['elevation_mae_m'])} cm, RMSE "
             f"{_cm(report['elevation_rmse_m'])} cm, p95 {_cm(report['elevation_p95_m'])} cm, "
             f"bias {_cm(report['elevation_bias_m'], True)} cm, max "
             f"{_cm(report['elevation_max_abs_m'])} cm (classified cells)",
             f"coverage      {_pct(report['coverage'])} of {c['corridor']} surveyed cells within "
             f"{p['corridor_m']} m of the path ({p['path'] or 'none'})",
             f"unclassified  {_pct(report['unclassified_fraction'])} of the defined cells",
             f"false obst.   {_pct(report['false_obstacle_rate'])} of the compared cells "
             f"({c['false_obstacle']} > {p['obstacle_m'] * 100:g} cm above the survey)"]
    rho = report["spearman_rho"]
    lines.append("error vs credibility (defined and surveyed cells): Spearman rho "
                 + ("-" if rho is None else f"{rho:+.3f}"))
    lines.append("  credibility     cells   MAE cm   p95 cm")
    for row in report["credibility_bins"]:
        mark = "" if row["classified"] else "  (unclassified)"
        lines.append(f"  {row['cred_lo']:.2f}-{row['cred_hi']:.2f}  {row['cells']:>10} "
                     f"{row['mae_m'] * 100:>8.2f} {row['p95_m'] * 100:>8.2f}{mark}")
    f = report["footholds"]
    if f["count"]:
        lines.append(f"footholds     {f['count']} decisions: {f['judged']} judged, {f['none']} "
                     f"without foothold, {f['unsurveyed']} chosen cells unsurveyed; tolerance "
                     f"{f['tolerance_m'] * 100:g} cm, edges > {f['edge_m'] * 100:g} cm; judged "
                     + ("where the foot comes down (foot frame)" if f.get("frame") == "foot"
                        else "at the chosen cell (map frame)"))
        m = f.get("map_frame")
        if m:
            lines.append(f"  at the chosen cells instead (map frame): expected "
                         f"{_pct(m['expected'])}, collision {_pct(m['collision'])}, early "
                         f"{_pct(m['early'])}; up steps {m['up']['count']}: expected "
                         f"{_pct(m['up']['expected'])}, collision {_pct(m['up']['collision'])}")
        lines.append("  group         n  expected collision    early   scan  mean dz cm  "
                     "edge dist cm chosen/nominal")
        groups = [(leg, g) for leg, g in f["per_leg"].items()] + [("all", f)] + \
            [(f"{k} steps", g) for k, g in f["steps"].items()]
        for name, g in groups:
            ed = g["edge_distance"]
            lines.append(f"  {name:<12}{g['count']:>4} {_pct(g['expected']):>9} "
                         f"{_pct(g['collision']):>9} {_pct(g['early']):>8} "
                         f"{_pct(g['scan_request_share']):>6} {_cm(g['mean_dz_m'], True):>10}  "
                         f"{_cm(ed['chosen_median_m'])}/{_cm(ed['nominal_median_m'])}")
    for note in report["notes"]:
        lines.append(f"note          {note}")
    return "\n".join(lines)


OUTCOME_STYLE = {"expected": ("o", "#2ca02c"), "collision": ("x", "#d62728"),
                 "early": ("^", "#ff7f0e"), "none": ("s", "#7f7f7f"),
                 "unsurveyed": ("+", "#9467bd")}
ERROR_CMAP = "RdBu_r"
ERROR_RANGE_M = 0.05


def write_metrics_png(path: Path, result: MetricsResult, *, force: bool = False) -> Path:
    """Return `path` after writing the error map with the foothold outcomes drawn on it.

    Classified cells with survey data are coloured by map - survey (red = map too high, blue =
    too low, saturating at +-5 cm); other cells are white. Each judged foothold is a marker
    at its chosen x, y by outcome; the robot path is a line. Deterministic bytes, as
    :mod:`aigtool.report.png` writes them.

    Raises
    ------
    OutputError
        `path` exists without `force`, or cannot be written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    from aigtool.report.files import write_bytes_atomic
    from aigtool.report.png import (
        DPI,
        FIGSIZE_IN,
        PATH_COLOR,
        axis_labels,
        default_style,
        moving_path,
        png_bytes,
    )

    g = result.grid
    err = g.elevation_m - result.survey_z_m
    mask = ~(g.classified & np.isfinite(result.survey_z_m))
    nx, ny = err.shape
    x0, y0 = g.origin_xy_m
    x1, y1 = x0 + nx * g.resolution_m, y0 + ny * g.resolution_m
    import matplotlib as mpl

    cmap = mpl.colormaps[ERROR_CMAP].with_extremes(bad="white")
    with default_style():
        fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        image = np.ma.masked_array(np.nan_to_num(err).T, mask=mask.T)
        mappable = ax.imshow(image, cmap=cmap, norm=Normalize(-ERROR_RANGE_M, ERROR_RANGE_M),
                             origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest",
                             aspect="equal")
        walked = moving_path(result.path_xy_m, g.resolution_m)
        if walked is not None:
            ax.plot(walked[:, 0], walked[:, 1], color=PATH_COLOR, linewidth=0.8,
                    label="robot path")
        if result.decisions is not None and result.outcomes is not None:
            dec = result.decisions
            for name in OUTCOMES:
                sel = result.outcomes == name
                if not sel.any():
                    continue
                xy = np.where(dec.chosen[sel][:, None], dec.chosen_m[sel, :2],
                              dec.nominal_m[sel, :2])
                marker, color = OUTCOME_STYLE[name]
                ax.scatter(xy[:, 0], xy[:, 1], s=9, marker=marker, c=color, linewidths=0.8,
                           label=f"{name} ({int(sel.sum())})")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize="x-small")
        ax.set_xlim(x0, x1 if nx else x0 + g.resolution_m)
        ax.set_ylim(y0, y1 if ny else y0 + g.resolution_m)
        axis_labels(ax, result.world_frame)
        mae = result.report.get("elevation_mae_m")
        ax.set_title("map - survey" + ("" if mae is None else f", MAE {mae * 100:.2f} cm"))
        cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
        fig.colorbar(mappable, cax=cax).set_label("elevation error [m]")
    return write_bytes_atomic(path, png_bytes(fig), force)
