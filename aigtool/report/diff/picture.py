"""The picture of `aigtool diff --png`: where two maps differ, in the 2D map and per 3D column."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from aigtool.report.builddir import BuildDir
from aigtool.report.diff.results import MapDiff
from aigtool.report.diff.summary import fmt_cells, fmt_mm
from aigtool.report.files import write_bytes_atomic

__all__ = ["RING_MAX_CELLS", "write_diff_png"]


_KIND_COLORS = {0: "#ffffff", 1: "#d9d9d9", 3: "#ff7f0e", 4: "#000000", 5: "#e377c2"}
_KIND_LABELS = {0: "never seen (A nor B)", 1: "equal", 3: "credibility only",
                4: "defined in A only", 5: "defined in B only"}
_CLASS_MARK = "#6a3d9a"
"""Mark (+) on the cells both maps saw that are classified in one only (credible in one, seen
but not yet credible in the other)."""


RING_MAX_CELLS = 500
"""Up to this many differing cells are also circled, so that a single 5 cm cell is visible."""


def _ring_cells(ax: Any, mask: np.ndarray, gx0: int, gy0: int, rx: float, ry: float) -> None:
    if not mask.any() or int(mask.sum()) > RING_MAX_CELLS:
        return
    i, j = np.nonzero(mask)  # C order: deterministic
    ax.scatter((gx0 + i + 0.5) * rx, (gy0 + j + 0.5) * ry, s=80, facecolors="none",
               edgecolors="black", linewidths=0.8)


def _class_change(ax: Any, d: MapDiff) -> None:
    """Mark the cells both maps saw that are classified in one only (labelled for the legend)."""
    m2 = d.map2d
    assert m2 is not None
    if m2.cred_min_ab is None or m2.classified_a.shape != m2.kind.shape:
        return
    # Of the cells both maps saw (a cell seen by one only has its own colour already).
    change = (m2.classified_a != m2.classified_b) & (m2.kind >= 1) & (m2.kind <= 3)
    ta, tb = m2.cred_min_ab
    limit = f"{ta:g}" if ta == tb else f"{ta:g} / {tb:g}"
    label = f"seen by both, classified (cred >= {limit}) in one only: {int(change.sum())}"
    i, j = np.nonzero(change)  # C order: deterministic
    res = m2.resolution_m
    ax.scatter((m2.gx0 + i + 0.5) * res, (m2.gy0 + j + 0.5) * res, s=14, marker="+",
               color=_CLASS_MARK, linewidths=0.9, label=label)


def _draw_2d(fig: Any, ax: Any, d: MapDiff, frame: str) -> None:
    """Draw the 2D panel: cells by kind, B - A height where beyond tolerance."""
    import matplotlib as mpl
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize, to_rgba
    from matplotlib.patches import Patch

    from aigtool.report.png import axis_labels, crop_box, scale_bar

    m2 = d.map2d
    assert m2 is not None
    rgba = np.zeros((*m2.kind.shape, 4), dtype=np.float64)
    for kind, color in _KIND_COLORS.items():
        rgba[m2.kind == kind] = to_rgba(color)
    hot = m2.kind == 2
    vmax = float(np.nanmax(np.abs(m2.dh_m[hot]))) if hot.any() else 0.0
    vmax = max(vmax, d.tol_height_m, 1e-6)
    norm = Normalize(vmin=-vmax, vmax=vmax)
    cmap = mpl.colormaps["RdBu_r"]
    if hot.any():
        rgba[hot] = cmap(norm(m2.dh_m[hot]))
    res = m2.resolution_m
    x0, y0 = m2.gx0 * res, m2.gy0 * res
    nx, ny = m2.kind.shape
    extent = (x0, x0 + max(nx, 1) * res, y0, y0 + max(ny, 1) * res)
    if m2.kind.size:
        ax.imshow(rgba.transpose(1, 0, 2), origin="lower", extent=extent,
                  interpolation="nearest", aspect="equal")
    else:
        ax.set_aspect("equal")
    _ring_cells(ax, m2.kind >= 2, m2.gx0, m2.gy0, res, res)
    if m2.kind.size:
        _class_change(ax, d)
    if m2.max_height_at_m is not None:
        ax.plot([m2.max_height_at_m[0]], [m2.max_height_at_m[1]], marker="x",
                color="black", markersize=9, linestyle="none",
                label=f"largest |B-A| {fmt_mm(m2.max_height_m)}")
    lo_x, hi_x, lo_y, hi_y = crop_box(m2.kind != 0, x0, y0, res)
    ax.set_xlim(lo_x, hi_x)
    ax.set_ylim(lo_y, hi_y)
    scale_bar(ax, hi_x - lo_x)
    handles = [Patch(facecolor=_KIND_COLORS[i], edgecolor="0.5", label=lab)
               for i, lab in _KIND_LABELS.items()]
    handles.append(Patch(facecolor=cmap(0.85), edgecolor="0.5", label="height differs "
                         "(colour bar)"))
    handles += ax.get_legend_handles_labels()[0]  # the marks and the largest difference
    # Below the maps, so that it hides none of them (constrained layout makes room).
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize="small",
               frameon=False)
    ax.set_title(f"2D map: {m2.n_differ} of {m2.n_compared} cells differ")
    axis_labels(ax, frame)
    cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax).set_label("height B - A [m]")


def _draw_3d(fig: Any, ax: Any, d: MapDiff, frame: str) -> None:
    """Draw the 3D panel: differing base-map cells per column."""
    import matplotlib as mpl
    from matplotlib.colors import Normalize

    from aigtool.report.png import axis_labels, crop_box, scale_bar

    m3 = d.map3d
    assert m3 is not None
    rx, ry = m3.resolution_m[0], m3.resolution_m[1]
    counts = m3.column_counts
    x0, y0 = m3.gx0 * rx, m3.gy0 * ry
    extent = (x0, x0 + counts.shape[0] * rx, y0, y0 + counts.shape[1] * ry)
    cmap = mpl.colormaps["Reds"].with_extremes(under="white")
    top = max(int(counts.max(initial=0)), 1)
    image = ax.imshow(counts.T.astype(np.float64), origin="lower", extent=extent,
                      interpolation="nearest", aspect="equal", cmap=cmap,
                      norm=Normalize(vmin=0.5, vmax=max(top, 1) + 0.5))
    _ring_cells(ax, counts > 0, m3.gx0, m3.gy0, rx, ry)
    ax.set_title(f"3D base map: {fmt_cells(m3.n_differ)} differ")
    if (counts > 0).any():
        # Cropped to the columns that differ, plus the margin.
        lo_x, hi_x, lo_y, hi_y = crop_box(counts > 0, x0, y0, rx)
        ax.set_xlim(lo_x, hi_x)
        ax.set_ylim(lo_y, hi_y)
    scale_bar(ax, ax.get_xlim()[1] - ax.get_xlim()[0])
    axis_labels(ax, frame)
    cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
    fig.colorbar(image, cax=cax).set_label("differing cells per column")


def _source_words(name: str) -> str:
    """Return a map's log name and duration (its build's ``summary.json``), else its file."""
    summary = BuildDir(Path(name).parent).summary_if_any() or {}
    try:
        log = summary["log"]
        return f"{Path(str(log['path'])).name}, {float(log['duration_s']):.0f} s"
    except (ValueError, KeyError, TypeError):
        return Path(name).name


def _extent_words(d: MapDiff) -> str:
    m2 = d.map2d
    if m2 is None or not (m2.kind != 0).any():
        return ""
    ix, iy = np.nonzero(m2.kind != 0)
    res = m2.resolution_m
    return (f", mapped {(ix.max() - ix.min() + 1) * res:.2f} x "
            f"{(iy.max() - iy.min() + 1) * res:.2f} m")


def _height_in(d: MapDiff) -> float:
    """Return the figure's height: it follows the cropped 2D map's shape (a walk is a strip)."""
    from aigtool.report.png import MIN_HEIGHT_IN, crop_box

    m2 = d.map2d
    if m2 is None or not m2.kind.size:
        return 6.0
    res = m2.resolution_m
    lo_x, hi_x, lo_y, hi_y = crop_box(m2.kind != 0, m2.gx0 * res, m2.gy0 * res, res)
    return min(6.0, max(MIN_HEIGHT_IN + 0.6, 5.0 * (hi_y - lo_y) / (hi_x - lo_x) + 2.4))


def diff_title(d: MapDiff) -> str:
    """Return the picture's title: the verdict, both maps' logs and durations, the extent."""
    verdict = "equal" if d.equal else "different"
    return (f"aigtool diff: {verdict}\nA {_source_words(d.a_name)} | B "
            f"{_source_words(d.b_name)}{_extent_words(d)}")


def write_diff_png(path: str | os.PathLike[str], d: MapDiff, *, frame: str = "odom",
                   force: bool = False) -> Path:
    """Return `path` after writing a picture of where the maps differ (PNG, deterministic).

    Left: the 2D map, cells coloured by B - A height where it is beyond tolerance (diverging
    scale, red = B higher), grey where equal, orange where only the credibility differs, black /
    pink where defined in A / B only, white where undefined in both; a cross marks the largest
    height difference, and up to :data:`RING_MAX_CELLS` differing cells are circled. Right (when
    the base maps were compared): differing 3D cells per column. Cells both maps saw that are
    classified in one only (credible in one, not yet in the other; each map's own
    ``cred_min``) are marked with a +. The 2D
    panel is cropped to the cells seen in either map plus a margin; both panels carry a scale
    bar and a colour bar. The title names both maps' logs and durations (from the builds'
    ``summary.json`` where there is one) and the extent. Axes in world metres (frame `frame`,
    ``pose.world_frame``), x right, y up.

    Raises
    ------
    OutputError
        The file exists without `force`, or cannot be written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from aigtool.report.png import DPI, default_style, png_bytes

    panels = [draw for draw, part in ((_draw_2d, d.map2d), (_draw_3d, d.map3d))
              if part is not None]
    with default_style():
        fig = Figure(figsize=(6.5 * max(len(panels), 1), _height_in(d)), dpi=DPI,
                     layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, max(len(panels), 1), squeeze=False)[0]
        for ax, draw in zip(axes, panels, strict=False):
            draw(fig, ax, d, frame)
        if not panels:
            axes[0].set_axis_off()
            axes[0].text(0.5, 0.5, "nothing compared (geometry differs)", ha="center",
                         va="center", transform=axes[0].transAxes)
        fig.suptitle(diff_title(d))
    return write_bytes_atomic(path, png_bytes(fig), force)
