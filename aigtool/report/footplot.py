"""The picture of one foothold decision (`aigtool footholds --plot N`): its foot map.

Two panels side by side, x right and y up as seen from above, in the build's world frame: the
foot map's heights (darker = higher) and its credibilities (darker = more credible). Both use
the conventions of the map pictures (:mod:`aigtool.report.png`): a cell never seen is white, a
cell seen but not yet credible (``cred < cred_min`` of the foothold search) grey, a classified
cell takes the colour scale; the legend under the panels names the three and the marks (the
nominal position P_v, the chosen cell P_p). Each panel is cropped to the seen cells, P_v and the
chosen cell plus one cell, and carries a scale bar and a colour bar. The title names the
decision and, below it, the log, its duration and the foot map's extent.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.report.files import write_bytes_atomic

__all__ = ["write_decision_png"]

NOMINAL_COLOR = "#d62728"
CHOSEN_COLOR = "#ff7f0e"


def _crop(seen: np.ndarray, x0: float, y0: float, cell_m: float,
          points: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    """Return the box of the seen cells and `points`, plus one cell, within the foot map."""
    nx, ny = seen.shape
    full = (x0, x0 + nx * cell_m, y0, y0 + ny * cell_m)
    xs: list[float] = [p[0] for p in points]
    ys: list[float] = [p[1] for p in points]
    if seen.any():
        ix, iy = np.nonzero(seen)
        xs += [x0 + ix.min() * cell_m, x0 + (ix.max() + 1) * cell_m]
        ys += [y0 + iy.min() * cell_m, y0 + (iy.max() + 1) * cell_m]
    if not xs:
        return full
    return (max(full[0], min(xs) - cell_m), min(full[1], max(xs) + cell_m),
            max(full[2], min(ys) - cell_m), min(full[3], max(ys) + cell_m))


def _height_range(elev: np.ndarray, classified: np.ndarray,
                  seen: np.ndarray) -> tuple[float, float]:
    """Return the height colour range: the classified cells' (the seen ones' if none)."""
    shown = elev[classified] if classified.any() else elev[seen]
    lo, hi = (float(shown.min()), float(shown.max())) if shown.size else (0.0, 1.0)
    if hi - lo < 1e-9:
        lo, hi = lo - 0.01, hi + 0.01
    return lo, hi


def _colour_maps() -> list[Any]:
    """Return the height and credibility colour maps (never seen: white)."""
    import matplotlib as mpl
    from matplotlib.colors import ListedColormap

    from aigtool.report.png import (
        CREDIBILITY_CMAP,
        CREDIBILITY_CMAP_RANGE,
        ELEVATION_CMAP,
        UNCLASSIFIED_COLOR,
    )

    credibility = ListedColormap(mpl.colormaps[CREDIBILITY_CMAP](
        np.linspace(*CREDIBILITY_CMAP_RANGE, 256)))
    return [mpl.colormaps[ELEVATION_CMAP].with_extremes(bad=UNCLASSIFIED_COLOR),
            credibility.with_extremes(bad=UNCLASSIFIED_COLOR)]


def _panel(fig: Any, ax: Any, values: np.ndarray, norm: Any, label: str, cmap: Any,
           classified: np.ndarray, weak: np.ndarray, extent: tuple[float, ...],
           cred_min: float) -> None:
    """Draw one panel's cells (classified in colour, not credible grey) and its colour bar."""
    from matplotlib.colors import ListedColormap

    from aigtool.report.png import NOT_CREDIBLE_COLOR

    im = ax.imshow(np.ma.masked_array(values.T, mask=~classified.T), cmap=cmap, norm=norm,
                   origin="lower", extent=extent, interpolation="nearest", aspect="equal")
    if weak.any():
        ax.imshow(np.ma.masked_array(np.zeros(weak.T.shape), mask=~weak.T),
                  cmap=ListedColormap([NOT_CREDIBLE_COLOR]), origin="lower", extent=extent,
                  interpolation="nearest", aspect="equal")
    bar = fig.colorbar(im, ax=ax, label=label, shrink=0.9)
    if label == "credibility":
        # Below this line cells are not credible: grey in the map.
        bar.ax.axhline(cred_min, color="black", linewidth=1.0)


def _marks(ax: Any, marks: list[tuple[float, float]], chosen: bool, cell_m: float) -> None:
    """Draw P_v (a cross) and, when there is one, the chosen cell P_p (a square)."""
    from matplotlib.patches import Rectangle

    ax.plot([marks[0][0]], [marks[0][1]], marker="x", color=NOMINAL_COLOR, markersize=10,
            mew=2, linestyle="none")
    if chosen:
        ax.add_patch(Rectangle((marks[1][0] - cell_m / 2, marks[1][1] - cell_m / 2), cell_m,
                               cell_m, fill=False, edgecolor=CHOSEN_COLOR, linewidth=2.5))


def _legend(fig: Any, cred_min: float, classified_color: Any, chosen: bool) -> None:
    """Add the legend under the panels: the three cell states and the two marks."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from aigtool.report.png import class_handles

    handles = [*class_handles(cred_min, classified_color),
               Line2D([], [], marker="x", color=NOMINAL_COLOR, mew=2, linestyle="none",
                      label="nominal P_v"),
               Patch(facecolor="none", edgecolor=CHOSEN_COLOR if chosen else "none",
                     linewidth=2.5, label="chosen P_p" if chosen else "no foothold chosen")]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles),
               fontsize="small", frameon=False)


def write_decision_png(path: str | os.PathLike[str], elevation_m: npt.ArrayLike,
                       credibility: npt.ArrayLike, *, origin_xy_m: Any, cell_m: float,
                       nominal_xy_m: Any, chosen_xy_m: Any | None, title: str = "",
                       cred_min: float = 0.0, frame: str = "odom", subtitle: str = "",
                       force: bool = False) -> Path:
    """Return `path` after drawing one decision's foot map as a PNG: heights and credibilities.

    Parameters
    ----------
    path : path
        The PNG to write (atomically).
    elevation_m, credibility : array_like, shape (n, n)
        The foot map, indexed [x, y]; NaN height = never seen.
    origin_xy_m : (float, float)
        World x, y (metres) of the minimum corner of cell [0, 0].
    cell_m : float
        Cell side, metres.
    nominal_xy_m : (float, float)
        P_v, world x, y.
    chosen_xy_m : (float, float) or None
        Centre of the chosen cell; None for "no foothold".
    title : str
        The first line of the title (the decision).
    cred_min : float
        The foothold search's threshold (``footholds.cred_min``): seen cells below it are grey.
    frame : str
        The world frame's name, on the axes (``pose.world_frame``).
    subtitle : str
        The log's name and duration; the foot map's extent is added.
    force : bool
        Replace an existing file.

    Raises
    ------
    ValueError
        Shapes that disagree, or `cred_min` outside [0, 1].
    OutputError
        The file exists without `force`, or cannot be written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    from aigtool.report.png import axis_labels, default_style, png_bytes, scale_bar

    elev = np.asarray(elevation_m, dtype=np.float64)
    cred = np.asarray(credibility, dtype=np.float64)
    if elev.ndim != 2 or cred.shape != elev.shape:
        raise ValueError(f"elevation_m and credibility must share one 2D shape, got "
                         f"{elev.shape} and {cred.shape}")
    if not (0.0 <= cred_min <= 1.0):
        raise ValueError(f"cred_min must be in [0, 1], got {cred_min!r}")
    x0, y0 = float(origin_xy_m[0]), float(origin_xy_m[1])
    nx, ny = elev.shape
    extent = (x0, x0 + nx * cell_m, y0, y0 + ny * cell_m)
    seen = np.isfinite(elev)
    weak = seen & ~(cred >= cred_min)
    classified = seen & ~weak
    lo, hi = _height_range(elev, classified, seen)
    cmaps = _colour_maps()
    marks = [(float(nominal_xy_m[0]), float(nominal_xy_m[1]))]
    if chosen_xy_m is not None:
        marks.append((float(chosen_xy_m[0]), float(chosen_xy_m[1])))
    box = _crop(seen, x0, y0, cell_m, marks)
    words = f"foot map {nx * cell_m:.2f} x {ny * cell_m:.2f} m, {int(seen.sum())} of " \
            f"{seen.size} cells seen"
    with default_style():
        fig = Figure(figsize=(10.0, 5.2), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, 2)
        panels = ((elev, Normalize(lo, hi), "height [m]"),
                  (cred, Normalize(0.0, 1.0), "credibility"))
        for ax, (values, norm, label), cmap in zip(axes, panels, cmaps, strict=True):
            _panel(fig, ax, values, norm, label, cmap, classified, weak, extent, cred_min)
            _marks(ax, marks, chosen_xy_m is not None, cell_m)
            ax.set_xlim(box[0], box[1])
            ax.set_ylim(box[2], box[3])
            scale_bar(ax, box[1] - box[0])
            axis_labels(ax, frame)
        _legend(fig, cred_min, cmaps[0](0.6), chosen_xy_m is not None)
        fig.suptitle("\n".join(t for t in (title, ", ".join(w for w in (subtitle, words) if w))
                               if t))
    return write_bytes_atomic(path, png_bytes(fig), force)
