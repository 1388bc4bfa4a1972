"""PNG pictures of the 2D maps (elevation, credibility) in the style of the paper's Fig. 3 and 4.

Conventions shared by every writer here:

- Map arrays are indexed ``[ix, iy]`` (x first, like the grid), cell ``[ix, iy]`` covering world
  x in ``[x0 + ix * res, x0 + (ix + 1) * res)`` and y likewise, where ``(x0, y0) = origin_xy_m``
  is the minimum corner of cell ``[0, 0]`` in the world frame (``pose.world_frame``, named on the
  axes; ``odom`` by default). ``imshow`` wants
  ``[row, column] = [iy, ix]``, so the writers transpose and draw with ``origin="lower"``: x to
  the right, y up, as seen from above.
- A cell never seen (NaN elevation) is white; one seen but not credible (``cred < cred_min``) is
  grey (:data:`NOT_CREDIBLE_COLOR`); a classified cell takes the colour scale. The legend names
  all three. The view is cropped to the seen cells and the robot's path plus
  :data:`CROP_MARGIN_M`. A path that never leaves its first cell (a sensor that never moved) is
  no path: neither drawn nor in the legend.
- Darker means higher (elevation, Fig. 4) and more credible (credibility, Fig. 3); neither
  colormap reaches white or that grey, so both stay reserved.
- The bytes are deterministic: fixed figure size and dpi, matplotlib's default style (a user's
  matplotlibrc is ignored), nearest-neighbour drawing, and no PNG text metadata (no Software key,
  no time stamp). The map area is about 550 x 450 pixels, so a map of more cells than that
  shows a nearest-neighbour subsample (no blending of unclassified white into values); the
  `.aig` and PLY files keep full resolution.

matplotlib is imported inside the functions, so importing this module costs nothing; no pyplot
and no global backend switch are involved (an Agg canvas is attached to each figure).
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from aigtool.report.files import write_bytes_atomic
from aigtool.report.maparrays import check_map2d

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FIGSIZE_IN = (7.0, 6.0)
DPI = 100
ELEVATION_CMAP = "viridis_r"
"""Sequential, perceptually uniform; reversed so that higher cells are darker (yellow = low)."""
CREDIBILITY_CMAP = "Blues"
CREDIBILITY_CMAP_RANGE = (0.2, 1.0)
"""Part of ``Blues`` used for credibility 0..1: pale blue (never white) to dark navy."""
PATH_COLOR = "#d62728"
UNCLASSIFIED_COLOR = "white"
"""Cells never seen (no elevation)."""
NOT_CREDIBLE_COLOR = "#bdbdbd"
"""Cells seen but not credible (``cred < cred_min``): neither white nor in either colormap."""
MAP_WIDTH_IN = 5.0
"""About the width of the map area in a picture, inches."""
MIN_HEIGHT_IN = 3.6
"""The lowest picture, inches."""
CROP_MARGIN_M = 0.3
"""The pictures show the seen cells' bounding box plus this margin (within the map's box)."""


_Checked = tuple[np.ndarray, np.ndarray, tuple[float, float], "np.ndarray | None"]


def _check_map(elevation_m: npt.ArrayLike, cred: npt.ArrayLike, origin_xy_m: Any,
               resolution_m: float, cred_min: float,
               path_xy_m: npt.ArrayLike | None) -> _Checked:
    elev, cr, origin = check_map2d(elevation_m, cred, origin_xy_m, resolution_m)
    if not (0.0 <= cred_min <= 1.0):
        raise ValueError(f"cred_min must be in [0, 1], got {cred_min!r}")
    path = None
    if path_xy_m is not None:
        path = np.asarray(path_xy_m, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 2:
            raise ValueError(f"path_xy_m must have shape (M, 2) (x, y in metres), got "
                             f"{path.shape}")
    return elev, cr, (float(origin[0]), float(origin[1])), path


def unclassified_mask(elevation_m: npt.ArrayLike, cred: npt.ArrayLike,
                      cred_min: float) -> np.ndarray:
    """Return the bool mask, shaped like the inputs, of the unclassified cells (white or grey).

    A cell is unclassified where its elevation is NaN or its credibility is NaN or below
    `cred_min`.
    """
    elev = np.asarray(elevation_m, dtype=np.float64)
    cr = np.asarray(cred, dtype=np.float64)
    return np.isnan(elev) | ~(cr >= cred_min)


ROBUST_PERCENTILES = (1.0, 99.0)
"""The elevation colours span these percentiles of the classified heights (docs/pipeline.md)."""


def elevation_colour_range(heights_m: npt.ArrayLike) -> tuple[float, float, str]:
    """Return ``(lo, hi, extend)``: the elevation colour range and the colour bar's arrows.

    The range is the 1st to 99th percentile of the classified heights, so that a few outlier
    cells do not stretch the scale over the whole map; ``extend`` ("neither", "min", "max" or
    "both") says on which ends heights lie beyond it (they take the end colours, and the colour
    bar shows an arrow there). A flat map gets a 10 cm range around its height.

    Examples
    --------
    >>> h = np.r_[np.linspace(-0.26, 0.135, 990), -0.9]
    >>> lo, hi, extend = elevation_colour_range(h)
    >>> bool(lo > -0.27), extend
    (True, 'both')
    """
    h = np.asarray(heights_m, dtype=np.float64).ravel()
    h = h[np.isfinite(h)]
    if not h.size:
        return 0.0, 1.0, "neither"
    full_lo, full_hi = float(h.min()), float(h.max())
    lo, hi = (float(v) for v in np.percentile(h, ROBUST_PERCENTILES))
    if hi - lo < 1e-9:
        # Nearly all cells at one height: a robust range would hide every step; use the full
        # range, and centre a flat map's range on its one height.
        lo, hi = full_lo, full_hi
        if hi - lo < 1e-9:
            return lo - 0.05, hi + 0.05, "neither"
    below, above = full_lo < lo, full_hi > hi
    extend = {(False, False): "neither", (True, False): "min", (False, True): "max",
              (True, True): "both"}[(below, above)]
    return lo, hi, extend


def _nice_length(span_m: float) -> float:
    # 1, 2 or 5 times a power of ten, about a fifth of the span: a scale bar a reader can use.
    target = max(span_m / 5.0, 1e-6)
    exp = math.floor(math.log10(target))
    for step in (5.0, 2.0, 1.0):
        if step * 10.0**exp <= target:
            return step * 10.0**exp
    return 10.0**exp  # pragma: no cover - 1 * 10**exp <= target always holds


def _length_label(length_m: float) -> str:
    if length_m >= 1.0:
        return f"{length_m:g} m"
    if length_m >= 0.01:
        return f"{length_m * 100:g} cm"
    return f"{length_m * 1000:g} mm"


def default_style() -> Any:
    """Return a context manager under which matplotlib draws with its default style.

    Every picture aigtool writes is drawn and saved under it, so that its bytes do not depend on
    the user's matplotlibrc.
    """
    # The output must not depend on the user's matplotlibrc: matplotlib's default style for the
    # duration of building and of saving (both read rcParams), restored afterwards.
    import matplotlib.style

    return matplotlib.style.context("default")


def moving_path(path_xy_m: npt.ArrayLike | None, resolution_m: float) -> np.ndarray | None:
    """Return the path (M, 2) if it leaves its first cell, else None (a sensor that never moved).

    Examples
    --------
    >>> moving_path(np.array([[0.0, 0.0], [0.01, 0.0]]), 0.05) is None
    True
    >>> moving_path(np.array([[0.0, 0.0], [0.3, 0.0]]), 0.05).shape
    (2, 2)
    """
    if path_xy_m is None:
        return None
    path = np.asarray(path_xy_m, dtype=np.float64)
    path = path[np.isfinite(path).all(axis=1)] if path.ndim == 2 else path
    if path.ndim != 2 or not len(path) or float(np.ptp(path, axis=0).max()) < resolution_m:
        return None
    return path


def crop_box(seen: np.ndarray, x0: float, y0: float, res: float,
             path_xy_m: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """Return (x_lo, x_hi, y_lo, y_hi): the seen cells plus CROP_MARGIN_M, inside the map.

    A path (M, 2) widens the box to hold it, with the same margin, beyond the map if need be.
    """
    nx, ny = seen.shape
    if not seen.any():
        box = (x0, x0 + max(nx, 1) * res, y0, y0 + max(ny, 1) * res)
    else:
        ix, iy = np.nonzero(seen)
        m = CROP_MARGIN_M
        box = (max(x0, x0 + ix.min() * res - m),
               min(x0 + nx * res, x0 + (ix.max() + 1) * res + m),
               max(y0, y0 + iy.min() * res - m),
               min(y0 + ny * res, y0 + (iy.max() + 1) * res + m))
    if path_xy_m is None or not len(path_xy_m):
        return box
    lo, hi = path_xy_m.min(axis=0) - CROP_MARGIN_M, path_xy_m.max(axis=0) + CROP_MARGIN_M
    return (min(box[0], float(lo[0])), max(box[1], float(hi[0])), min(box[2], float(lo[1])),
            max(box[3], float(hi[1])))


def axis_labels(ax: Axes, frame: str) -> None:
    """Label the axes x and y in metres, in the world frame `frame`."""
    ax.set_xlabel(f"x [m] ({frame})")
    ax.set_ylabel(f"y [m] ({frame})")


def scale_bar(ax: Axes, span_m: float) -> None:
    """Add a scale bar of a round length, about a fifth of `span_m`, at the lower right."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    length = _nice_length(span_m)
    ax.add_artist(AnchoredSizeBar(ax.transData, length, _length_label(length),
                                  loc="lower right", pad=0.4, borderpad=0.5, sep=3,
                                  frameon=True, size_vertical=0))


def class_handles(cred_min: float, classified_color: Any) -> list[Any]:
    """Return the legend entries of the three cell states: never seen, seen, classified."""
    from matplotlib.patches import Patch

    return [Patch(facecolor=UNCLASSIFIED_COLOR, edgecolor="#888888", label="never seen"),
            Patch(facecolor=NOT_CREDIBLE_COLOR, edgecolor="#888888",
                  label=f"seen, credibility < {cred_min:g}"),
            Patch(facecolor=classified_color, edgecolor="#888888",
                  label="classified (colour bar)")]


def _draw_not_credible(ax: Axes, weak: np.ndarray, extent: tuple[float, ...]) -> None:
    """Draw the cells seen but not credible (`weak`, [ix, iy]) in NOT_CREDIBLE_COLOR."""
    from matplotlib.colors import ListedColormap

    ax.imshow(np.ma.masked_array(np.zeros(weak.T.shape), mask=~weak.T),
              cmap=ListedColormap([NOT_CREDIBLE_COLOR]), origin="lower", extent=extent,
              interpolation="nearest", aspect="equal")


def _legend(fig: Figure, ax: Axes, cred_min: float, classified_color: Any) -> None:
    """Add the legend (never seen, seen but not credible, classified, the path) below the map."""
    handles, _ = ax.get_legend_handles_labels()
    handles = [*class_handles(cred_min, classified_color), *handles]
    # Below the map, so that it hides none of it (constrained layout makes room).
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles),
               fontsize="small", frameon=False)


def _map_figure(kind: str, elevation_m: npt.ArrayLike, cred: npt.ArrayLike, *,
                origin_xy_m: Any, resolution_m: float, cred_min: float,
                path_xy_m: npt.ArrayLike | None, title: str,
                frame: str = "odom") -> tuple[Figure, Axes]:
    """Return the figure and map axes of an elevation or credibility picture (not saved)."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.figure import Figure

    elev, cr, (x0, y0), path = _check_map(elevation_m, cred, origin_xy_m, resolution_m,
                                          cred_min, path_xy_m)
    path = moving_path(path, resolution_m)
    nx, ny = elev.shape
    mask = unclassified_mask(elev, cr, cred_min)
    if kind == "elevation":
        values = elev
        cmap = mpl.colormaps[ELEVATION_CMAP]
        lo, hi, extend = elevation_colour_range(values[~mask])
        norm = Normalize(vmin=lo, vmax=hi)
        bar_label = "elevation [m]" if extend == "neither" else \
            f"elevation [m], {ROBUST_PERCENTILES[0]:g}-{ROBUST_PERCENTILES[1]:g}th percentile\n" \
            "(arrows: beyond)"
    else:
        values = cr
        base = mpl.colormaps[CREDIBILITY_CMAP]
        cmap = ListedColormap(base(np.linspace(*CREDIBILITY_CMAP_RANGE, 256)),
                              name=f"{CREDIBILITY_CMAP}_aig")
        norm = Normalize(vmin=0.0, vmax=1.0)
        bar_label = "credibility"
        extend = "neither"
    cmap = cmap.with_extremes(bad=UNCLASSIFIED_COLOR)  # a copy: the registered one is untouched

    x1, y1 = x0 + nx * resolution_m, y0 + ny * resolution_m
    weak = np.isfinite(elev) & mask  # seen, but not credible
    lo_x, hi_x, lo_y, hi_y = crop_box(np.isfinite(elev), x0, y0, resolution_m, path)
    # The figure's height follows the cropped map's shape (a long walk is a flat strip), within
    # a range that keeps the colour bar and the legend legible.
    height = min(FIGSIZE_IN[1], max(MIN_HEIGHT_IN,
                                    MAP_WIDTH_IN * (hi_y - lo_y) / (hi_x - lo_x) + 1.6))
    with default_style():
        fig = Figure(figsize=(FIGSIZE_IN[0], height), dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        if elev.size:
            # Transpose: the arrays are [ix, iy], imshow rows are y.
            image = np.ma.masked_array(values.T, mask=mask.T)
            mappable: Any = ax.imshow(image, cmap=cmap, norm=norm, origin="lower",
                                      extent=(x0, x1, y0, y1), interpolation="nearest",
                                      aspect="equal")
            if weak.any():
                _draw_not_credible(ax, weak, (x0, x1, y0, y1))
        else:
            from matplotlib.cm import ScalarMappable
            mappable = ScalarMappable(norm=norm, cmap=cmap)
            ax.set_aspect("equal")
            ax.text(0.5, 0.5, "no cells", transform=ax.transAxes, ha="center", va="center")
        if path is not None and len(path):
            ax.plot(path[:, 0], path[:, 1], color=PATH_COLOR, linewidth=1.2, label="robot path")
        _legend(fig, ax, cred_min, cmap(0.6))
        ax.set_xlim(lo_x, hi_x)
        ax.set_ylim(lo_y, hi_y)
        scale_bar(ax, hi_x - lo_x)
        axis_labels(ax, frame)
        ax.set_title(title)
        # An inset in axes coordinates keeps the colour bar exactly as tall as the map after the
        # equal aspect has shrunk it, and constrained layout makes room for it.
        cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
        cbar = fig.colorbar(mappable, cax=cax, extend=extend)
        cbar.set_label(bar_label)
        if kind == "credibility":
            # Below this line cells are not credible: grey in the map.
            cbar.ax.axhline(cred_min, color="black", linewidth=1.0)
    return fig, ax


def png_bytes(fig: Figure) -> bytes:
    """Return the PNG bytes of `fig`: no time stamp and no software chunk (deterministic)."""
    buf = io.BytesIO()
    with default_style():
        # Software=None drops the only text chunk Agg adds; PNG gets no time stamp by default.
        fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def preload() -> None:
    """Import the matplotlib modules that drawing a map needs (a worker does it ahead)."""
    import importlib

    for name in ("matplotlib.figure", "matplotlib.backends.backend_agg", "matplotlib.colors",
                 "matplotlib.style", "mpl_toolkits.axes_grid1.anchored_artists", "PIL.Image"):
        importlib.import_module(name)
    # The first PNG saved imports PIL's other format plugins, the first text loads the font:
    # done here, once, so that neither the worker nor the child it forks to draw pays it.
    from matplotlib import font_manager
    from PIL import Image

    Image.preinit()
    with default_style():
        font_manager.get_font(font_manager.findfont(font_manager.FontProperties()))


def map_png(kind: str, elevation_m: npt.ArrayLike, cred: npt.ArrayLike, *, origin_xy_m: Any,
            resolution_m: float, cred_min: float, path_xy_m: npt.ArrayLike | None = None,
            title: str = "", frame: str = "odom") -> bytes:
    """Return the bytes of the ``elevation`` or ``credibility`` PNG (see the writers below)."""
    if kind not in ("elevation", "credibility"):
        raise ValueError(f"kind must be elevation or credibility, got {kind!r}")
    fig, _ = _map_figure(kind, elevation_m, cred, origin_xy_m=origin_xy_m,
                         resolution_m=resolution_m, cred_min=cred_min, path_xy_m=path_xy_m,
                         title=title, frame=frame)
    return png_bytes(fig)


def write_elevation_png(path: str | os.PathLike[str], elevation_m: npt.ArrayLike,
                        cred: npt.ArrayLike, *, origin_xy_m: Any, resolution_m: float,
                        cred_min: float, path_xy_m: npt.ArrayLike | None = None,
                        title: str = "", frame: str = "odom", force: bool = False) -> Path:
    """Return `path` after writing the elevation map as a PNG (darker = higher, Fig. 4).

    Parameters
    ----------
    path : path
        The PNG file to write (atomically, see :func:`aigtool.report.files.write_bytes_atomic`).
    elevation_m : array_like, shape (nx, ny), float
        Elevation of each cell in metres (world frame `frame`, z up), indexed ``[ix, iy]``;
        NaN = undefined.
    cred : array_like, shape (nx, ny), float
        Credibility in [0, 1] of each cell.
    origin_xy_m : (float, float)
        World x, y in metres of the minimum corner of cell ``[0, 0]``.
    resolution_m : float
        Cell side in metres.
    cred_min : float
        Cells with a lower credibility are drawn grey, cells never seen (NaN elevation) white.
    path_xy_m : array_like, shape (M, 2), optional
        The robot's path, world x, y in metres, drawn as a line (not when it stays in one
        cell: a sensor that never moved).
    title : str
        Figure title.
    frame : str
        The world frame's name, on the axes (``pose.world_frame``).
    force : bool
        Replace an existing file.

    Raises
    ------
    ValueError
        Bad shapes or parameters (the message names the parameter).
    OutputError
        The file exists without `force`, or cannot be written.
    """
    data = map_png("elevation", elevation_m, cred, origin_xy_m=origin_xy_m,
                   resolution_m=resolution_m, cred_min=cred_min, path_xy_m=path_xy_m,
                   title=title, frame=frame)
    return write_bytes_atomic(path, data, force)


def write_credibility_png(path: str | os.PathLike[str], elevation_m: npt.ArrayLike,
                          cred: npt.ArrayLike, *, origin_xy_m: Any, resolution_m: float,
                          cred_min: float, path_xy_m: npt.ArrayLike | None = None,
                          title: str = "", frame: str = "odom", force: bool = False) -> Path:
    """Return `path` after writing the credibility map as a PNG (darker = more credible, Fig. 3).

    Takes the same arguments as :func:`write_elevation_png`; the colour scale is credibility
    0..1 with a line at `cred_min`. Cells with NaN elevation are white, ``cred < cred_min`` grey.

    Raises
    ------
    ValueError
        Bad shapes or parameters (the message names the parameter).
    OutputError
        The file exists without `force`, or cannot be written.
    """
    data = map_png("credibility", elevation_m, cred, origin_xy_m=origin_xy_m,
                   resolution_m=resolution_m, cred_min=cred_min, path_xy_m=path_xy_m,
                   title=title, frame=frame)
    return write_bytes_atomic(path, data, force)
