"""The tables and pictures of `aigtool compare`: one row per cell model (docs/models.md).

Works on the JSON-able report that :func:`aigtool.compare.compare_report` builds:
``{"models": {NAME: {elevation_mae_m, ..., curve: [...]}}, ...}``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.report.files import write_bytes_atomic
from aigtool.report.png import CREDIBILITY_CMAP, ELEVATION_CMAP, unclassified_mask

__all__ = ["COLUMNS", "CURVE_COLUMNS", "format_table", "side_by_side_png", "table_csv",
           "curve_csv", "curve_png"]

COLUMNS = ("model", "elevation_mae_m", "elevation_rmse_m", "elevation_p95_m",
           "elevation_max_abs_m", "coverage", "unclassified_fraction", "false_obstacle_rate",
           "outlier_acceptance", "outlier_only_cells", "footholds_judged", "footholds_expected",
           "footholds_collision", "footholds_early", "scans_to_target", "pipeline_s",
           "update_s")
"""Columns of compare.csv, in order (fractions 0..1, metres, seconds)."""
CURVE_COLUMNS = ("model", "k", "elevation_mae_m", "elevation_p95_m", "coverage",
                 "false_obstacle_rate")


def _cm(v: Any) -> str:
    return "-" if v is None else f"{v * 100:.2f}"


def _pct(v: Any) -> str:
    return "-" if v is None else f"{v * 100:.1f}"


def format_table(report: Mapping[str, Any]) -> str:
    """Return the terminal table: one line per model."""
    head = (f"{'model':<9} {'MAE cm':>7} {'RMSE':>6} {'p95':>6} {'max':>6} {'cover %':>7} "
            f"{'uncl %':>6} {'false %':>7} {'outl %':>6} {'foot ok %':>9} {'scans':>5} "
            f"{'update s':>8}")
    lines = [head]
    for name, m in report["models"].items():
        scans = m["scans_to_target"]
        lines.append(
            f"{name:<9} {_cm(m['elevation_mae_m']):>7} {_cm(m['elevation_rmse_m']):>6} "
            f"{_cm(m['elevation_p95_m']):>6} {_cm(m['elevation_max_abs_m']):>6} "
            f"{_pct(m['coverage']):>7} {_pct(m['unclassified_fraction']):>6} "
            f"{_pct(m['false_obstacle_rate']):>7} {_pct(m['outlier_acceptance']):>6} "
            f"{_pct(m['footholds_expected']):>9} {'-' if scans is None else scans:>5} "
            f"{m['update_s']:>8.2f}")
    t = report["target"]
    lines.append(f"scans: readings per cell needed for MAE <= {t['mae_m'] * 100:g} cm at "
                 f"{t['coverage'] * 100:g} % coverage (k = 1..{t['passes']}; - = not reached); "
                 f"outl: classified share of the {report['outlier_m'] * 100:g}-cm outlier-only "
                 f"cells")
    return "\n".join(lines)


def _csv(rows: Sequence[Sequence[Any]]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for row in rows:
        w.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)
                    for v in row])
    return buf.getvalue().encode()


def table_csv(report: Mapping[str, Any]) -> bytes:
    """Return compare.csv: the header :data:`COLUMNS`, one row per model."""
    rows: list[Sequence[Any]] = [COLUMNS]
    for name, m in report["models"].items():
        rows.append([name, *(m[c] for c in COLUMNS[1:])])
    return _csv(rows)


def curve_csv(report: Mapping[str, Any]) -> bytes:
    """Return curve.csv: error and coverage after at most k readings per cell, per model."""
    rows: list[Sequence[Any]] = [CURVE_COLUMNS]
    for name, m in report["models"].items():
        for p in m["curve"]:
            rows.append([name, *(p[c] for c in CURVE_COLUMNS[1:])])
    return _csv(rows)


def _figure(w_in: float, h_in: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def side_by_side_png(path: Path, rasters: Mapping[str, tuple[npt.NDArray[np.float64],
                                                             npt.NDArray[np.float64]]],
                     *, origin_xy_m: tuple[float, float], resolution_m: float,
                     cred_min: float, force: bool = False) -> Path:
    """Write the elevation (one colour scale for all) and credibility of every model, a row each.

    `rasters` maps a model name to its (elevation, credibility) arrays ``[ix, iy]`` on one box.
    """
    import matplotlib as mpl
    import matplotlib.style
    from matplotlib.colors import Normalize

    shown = [e[~unclassified_mask(e, c, cred_min)] for e, c in rasters.values()]
    values = np.concatenate(shown) if shown else np.zeros(0)
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    if hi - lo < 1e-9:
        lo, hi = lo - 0.05, hi + 0.05
    n = len(rasters)
    with matplotlib.style.context("default"):
        fig = _figure(10.0, 2.6 * n + 0.6)
        axes = fig.subplots(n, 2, squeeze=False)
        x0, y0 = origin_xy_m
        for row, (name, (elev, cred)) in enumerate(rasters.items()):
            nx, ny = elev.shape
            extent = (x0, x0 + nx * resolution_m, y0, y0 + ny * resolution_m)
            mask = unclassified_mask(elev, cred, cred_min)
            for col, (vals, cmap, norm, label) in enumerate((
                    (elev, ELEVATION_CMAP, Normalize(lo, hi), "elevation [m]"),
                    (cred, CREDIBILITY_CMAP, Normalize(0.0, 1.0), "credibility"))):
                ax = axes[row][col]
                img = np.ma.masked_array(vals, mask=mask if col == 0 else ~np.isfinite(elev))
                cm = mpl.colormaps[cmap].with_extremes(bad="white")
                im = ax.imshow(img.T, origin="lower", extent=extent, cmap=cm, norm=norm,
                               interpolation="nearest")
                ax.set_title(f"{name}: {label}", fontsize=9)
                ax.tick_params(labelsize=7)
                fig.colorbar(im, ax=ax, shrink=0.8)
        fig.tight_layout()
        data = _png(fig)
    return write_bytes_atomic(path, data, force=force)


def curve_png(path: Path, report: Mapping[str, Any], *, force: bool = False) -> Path:
    """Write the measurements-needed curve: MAE and coverage against k, a line per model."""
    import matplotlib.style

    t = report["target"]
    with matplotlib.style.context("default"):
        fig = _figure(10.0, 4.0)
        ax_e, ax_c = fig.subplots(1, 2)
        for name, m in report["models"].items():
            k = [p["k"] for p in m["curve"]]
            mae = [np.nan if p["elevation_mae_m"] is None else p["elevation_mae_m"] * 100
                   for p in m["curve"]]
            cov = [np.nan if p["coverage"] is None else p["coverage"] * 100 for p in m["curve"]]
            ax_e.plot(k, mae, marker="o", label=name)
            ax_c.plot(k, cov, marker="o", label=name)
        ax_e.axhline(t["mae_m"] * 100, color="grey", linestyle="--", linewidth=1)
        ax_c.axhline(t["coverage"] * 100, color="grey", linestyle="--", linewidth=1)
        ax_e.set_xlabel("readings per cell, at most k")
        ax_c.set_xlabel("readings per cell, at most k")
        ax_e.set_ylabel("elevation MAE [cm]")
        ax_c.set_ylabel("coverage [%]")
        ax_c.legend(fontsize=8)
        fig.tight_layout()
        data = _png(fig)
    return write_bytes_atomic(path, data, force=force)
