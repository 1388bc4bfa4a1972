"""``aigtool report``: one self-contained HTML page of a build, to send to a colleague.

The page needs no network and no script: CSS inline, every picture a ``data:image/png;base64``
URI. It holds what the log held (sensors used and dropped), the elevation, credibility and
classification maps, the foothold decisions (with their outcomes when a survey is given), the
metrics against the survey, the scan requests over time and the provenance. Its bytes depend
only on the build (and the survey): no time stamp, host or user name.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from aigtool.report.buildview import BuildView

__all__ = ["classification_png", "report_html", "scan_requests_png"]

CLASS_COLOURS = ("#ffffff", "#f4a582", "#4393c3")
"""Classification map: never seen, seen but not credible (cred < cred_min), classified."""
CLASS_NAMES = ("never seen", "seen, not credible", "classified")

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:2em auto;
max-width:1100px;color:#222;line-height:1.4;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.8em}table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}.maps{display:flex;flex-wrap:wrap;gap:1em}
.maps figure{margin:0}figcaption{font-size:.85em;color:#555;max-width:700px}
img{max-width:100%;height:auto;border:1px solid #ddd}pre{background:#f7f7f7;padding:.8em;
overflow-x:auto;font-size:.8em}.muted{color:#666}code{font-size:.9em}
.scroll{max-height:28em;overflow-y:auto;display:inline-block}
"""


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{_e(alt)}">'


def _table(head: Sequence[str], rows: Iterable[Sequence[Any]], left: int = 1) -> str:
    out = ["<table>"]
    if any(head):
        out.append("<tr>" + "".join(f'<th class="{"l" if i < left else ""}">{_e(h)}</th>'
                                    for i, h in enumerate(head)) + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{_e(v)}</td>'
                                    for i, v in enumerate(row)) + "</tr>")
    return "".join(out) + "</table>"


def _fig(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _default_style() -> Any:
    # matplotlib's default style, whatever the user's matplotlibrc says (as report/png.py).
    import matplotlib.style

    return matplotlib.style.context("default")


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    with _default_style():
        fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def classification_png(view: BuildView, outcomes: Sequence[str] | None = None) -> bytes:
    """Return the classification map as a PNG: never seen, seen but not credible, classified.

    The foothold decisions are drawn on it: the chosen cells, coloured by outcome when
    `outcomes` is given.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    seen = np.isfinite(view.elevation_m)
    kind = np.where(view.classified(), 2, np.where(seen, 1, 0))
    nx, ny = kind.shape
    x0, y0 = view.origin_xy_m
    res = view.resolution_m
    with _default_style():
        fig = _fig(7.0, 5.5)
        ax = fig.add_subplot()
        ax.imshow(kind.T, origin="lower", cmap=ListedColormap(CLASS_COLOURS), vmin=0, vmax=2,
                  extent=(x0, x0 + nx * res, y0, y0 + ny * res), interpolation="nearest")
        handles = [Patch(facecolor=c, edgecolor="#888", label=f"{n} ({int((kind == i).sum())})")
                   for i, (c, n) in enumerate(zip(CLASS_COLOURS, CLASS_NAMES, strict=True))]
        rows = view.decisions
        if rows:
            from aigtool.report.foxglove import OUTCOME_COLOURS

            xs = [r["chosen_x"] if r["foothold"] == "chosen" else r["nominal_x"] for r in rows]
            ys = [r["chosen_y"] if r["foothold"] == "chosen" else r["nominal_y"] for r in rows]
            names = list(outcomes) if outcomes is not None else [r["foothold"] for r in rows]
            for name in sorted(set(names)):
                sel = [i for i, n in enumerate(names) if n == name]
                ax.scatter([xs[i] for i in sel], [ys[i] for i in sel], s=9,
                           color=OUTCOME_COLOURS.get(name, OUTCOME_COLOURS["none"])[:3],
                           label=f"foothold: {name} ({len(sel)})", zorder=3)
        ax.legend(handles=handles + ax.get_legend_handles_labels()[0], loc="upper right",
                  fontsize="small", framealpha=0.9)
        if seen.any():
            # The seen area plus a margin, not the whole window.
            ix, iy = np.nonzero(seen)
            margin = 0.25
            ax.set_xlim(x0 + ix.min() * res - margin, x0 + (ix.max() + 1) * res + margin)
            ax.set_ylim(y0 + iy.min() * res - margin, y0 + (iy.max() + 1) * res + margin)
        ax.set_xlabel(f"x [m] ({view.world_frame})")
        ax.set_ylabel(f"y [m] ({view.world_frame})")
        ax.set_title(f"classification (cred_min {view.cred_min:g})")
        return _png(fig)


def scan_requests_png(view: BuildView) -> bytes | None:
    """Return the scan requests over time as a PNG (cumulative and per 10 s), None if no data."""
    rows = view.decisions
    if not rows:
        return None

    t0 = rows[0]["t_ns"]
    t = np.array([(r["t_ns"] - t0) * 1e-9 for r in rows])
    req = np.array([bool(r["scan_request"]) for r in rows])
    with _default_style():
        fig = _fig(7.0, 3.2)
        ax = fig.add_subplot()
        ax.step(t, np.cumsum(req), where="post", color="#1f77b4", label="scan requests")
        ax.step(t, np.arange(1, len(t) + 1), where="post", color="#aaaaaa",
                label="decisions")
        ax.set_xlabel("time since the first decision [s]")
        ax.set_ylabel("count")
        ax2 = ax.twinx()
        edges = np.arange(0.0, max(float(t[-1]), 10.0) + 10.0, 10.0)
        share = [float(req[(t >= a) & (t < b)].mean()) if ((t >= a) & (t < b)).any()
                 else math.nan for a, b in zip(edges[:-1], edges[1:], strict=True)]
        ax2.plot(edges[:-1] + 5.0, share, "o-", color="#ff7f0e", markersize=3,
                 label="share per 10 s")
        ax2.set_ylim(0, 1.05)
        ax2.set_ylabel("share of decisions")
        lines = ax.get_legend_handles_labels()
        more = ax2.get_legend_handles_labels()
        ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper left", fontsize="small")
        return _png(fig)


def _log_section(view: BuildView) -> str:
    s = view.summary
    log = s["log"]
    rows = [("log", log["path"]), ("format", log.get("format", "")),
            ("duration", f"{log.get('duration_s', 0):.1f} s"), ("records", log.get("records")),
            ("pose source", s.get("pose_source", "")),
            ("late records dropped", log.get("late_records_dropped")),
            ("bytes skipped", log.get("bytes_skipped")), ("CRC errors", log.get("crc_errors")),
            ("time going backwards", log.get("time_backwards"))]
    sensors = [(name, v.get("readings"), v.get("used"), v.get("dropped_out_of_range"),
                v.get("dropped_no_pose"), v.get("dropped_no_geometry"), v.get("cells_updated"))
               for name, v in s.get("sensors", {}).items()]
    unused = [n for n, v in s.get("sensors", {}).items() if not v.get("readings")]
    return ("<h2>What the log held</h2>" + _table(("", ""), rows, left=2)
            + "<h3>Sensors</h3>"
            + _table(("sensor", "readings", "used", "out of range", "no pose",
                      "no sensor mount", "cells updated"), sensors)
            + (f'<p class="muted">Not in the log: {_e(", ".join(unused))}.</p>' if unused
               else ""))


def _maps_section(view: BuildView, pngs: dict[str, bytes], outcomes: Any) -> str:
    m = view.summary.get("map", {})
    figs = []
    for name, caption in (("elevation.png", "Elevation (the build's elevation.png)."),
                          ("credibility.png", "Credibility (the build's credibility.png).")):
        if name in pngs:
            figs.append(f"<figure>{_img(pngs[name], name)}<figcaption>{_e(caption)}"
                        f"</figcaption></figure>")
    figs.append(f"<figure>{_img(classification_png(view, outcomes), 'classification')}"
                "<figcaption>Classification: white never seen, orange seen but below "
                "cred_min, blue classified; the dots are the footholds.</figcaption></figure>")
    nx, ny = view.elevation_m.shape
    stats = [("cells defined", m.get("cells_defined")),
             ("cells classified", m.get("cells_classified")),
             ("mean credibility", m.get("credibility_mean")),
             ("extent", f"{nx} x {ny} cells of {view.resolution_m:g} m "
                        f"({nx * view.resolution_m:.2f} x {ny * view.resolution_m:.2f} m)")]
    return ("<h2>Maps</h2>" + _table(("", ""), stats, left=2)
            + '<div class="maps">' + "".join(figs) + "</div>")


_DECISION_COLUMNS = ("index", "t_s", "leg", "chosen x", "chosen y", "chosen z", "cred_L",
                     "scan", "defined", "foothold")


def _decisions_section(view: BuildView, outcomes: Any) -> str:
    rows = view.decisions
    counts = view.summary.get("footholds", {})
    head = [f"{counts.get('decisions', len(rows))} decisions, {counts.get('chosen', '?')} with "
            f"a foothold, {counts.get('scan_requests', '?')} scan requests."]
    table_rows = []
    for i, r in enumerate(rows):
        def f(v: float) -> str:
            return "" if not math.isfinite(v) else f"{v:.3f}"
        table_rows.append((r["index"], f"{r['t_ns'] * 1e-9:.3f}", r["leg"], f(r["chosen_x"]),
                           f(r["chosen_y"]), f(r["chosen_z"]), f"{r['cred_L']:.3f}",
                           "yes" if r["scan_request"] else "no",
                           f"{r['n_defined']}/{r['n_cells']}",
                           outcomes[i] if outcomes is not None else r["foothold"]))
    cols = list(_DECISION_COLUMNS)
    if outcomes is not None:
        cols[-1] = "outcome"
    return ("<h2>Footholds</h2><p>" + _e(" ".join(head)) + "</p>"
            + '<div class="scroll">' + _table(cols, table_rows, left=0) + "</div>")


def _metrics_section(metrics: Any) -> str:
    if metrics is None:
        return ("<h2>Metrics</h2><p class=\"muted\">No survey given (<code>aigtool report "
                "--survey FILE</code> measures the map and the footholds against it).</p>")
    from aigtool.report.metrics import format_table

    r = metrics.report

    def cm(v: Any) -> str:
        return "-" if v is None else f"{v * 100:.2f} cm"

    def pct(v: Any) -> str:
        return "-" if v is None else f"{v * 100:.1f} %"

    rows = [("elevation MAE", cm(r["elevation_mae_m"])),
            ("elevation RMSE", cm(r["elevation_rmse_m"])),
            ("elevation p95", cm(r["elevation_p95_m"])),
            ("elevation bias", cm(r["elevation_bias_m"])),
            ("coverage of the walked corridor", pct(r["coverage"])),
            ("unclassified", pct(r["unclassified_fraction"])),
            ("false obstacles", pct(r["false_obstacle_rate"]))]
    f = r["footholds"]
    if f.get("count"):
        rows += [("footholds as expected", pct(f.get("expected"))),
                 ("footholds colliding", pct(f.get("collision"))),
                 ("footholds early", pct(f.get("early")))]
    png = ""
    if metrics.png is not None:
        png = ('<div class="maps"><figure>' + _img(metrics.png, "error map")
               + "<figcaption>Map error against the survey, footholds by outcome."
                 "</figcaption></figure></div>")
    return ("<h2>Metrics against the survey</h2>" + _table(("metric", "value"), rows)
            + png + "<pre>" + _e(format_table(r)) + "</pre>")


def _provenance_section(view: BuildView) -> str:
    prov = view.provenance
    rows = [(k, prov.get(k, "")) for k in ("input_sha256", "config_sha256", "rules_sha256",
                                           "tool_version")]
    return ("<h2>Provenance</h2>" + _table(("", ""), rows, left=2)
            + '<p class="muted">The same log, configuration, rules and version give the same '
              "map bytes (docs/map-format.md).</p>")


def report_html(view: BuildView, pngs: dict[str, bytes], *, metrics: Any = None,
                outcomes: Sequence[str] | None = None) -> str:
    """Return the report page of the build `view`.

    Parameters
    ----------
    view : BuildView
        The build.
    pngs : dict of str to bytes
        The build's pictures by file name (``elevation.png``, ``credibility.png``).
    metrics : object, optional
        Has ``report`` (:func:`aigtool.report.metrics.compute_metrics`' report) and ``png``
        (the error map's bytes, or None); None without a survey.
    outcomes : sequence of str, optional
        Each decision's outcome against the survey.
    """
    log = view.summary["log"]
    name = str(log["path"]).rstrip("/").rsplit("/", 1)[-1]
    title = f"aigtool report: {name}"
    scans = scan_requests_png(view)
    scan_part = ("<h2>Scan requests over time</h2>" + _img(scans, "scan requests")
                 if scans is not None else "")
    body = (f"<h1>{_e(title)}</h1><p class=\"muted\">{_e(log.get('format', ''))} log of "
            f"{float(log.get('duration_s', 0)):.1f} s, built by aigtool "
            f"{_e(view.provenance.get('tool_version', ''))}. Models' comparison: none in this "
            "build.</p>"
            + _log_section(view) + _maps_section(view, pngs, outcomes)
            + _decisions_section(view, outcomes) + scan_part + _metrics_section(metrics)
            + _provenance_section(view))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_e(title)}</title><meta name=\"viewport\" "
            "content=\"width=device-width, initial-scale=1\">"
            f"<style>{_CSS}</style></head><body>{body}</body></html>\n")
