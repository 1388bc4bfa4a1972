"""Tests of the elevation and credibility PNGs, compared as decoded pixels, not bytes."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.image
import numpy as np
import pytest

from aigtool.errors import OutputError
from aigtool.report import png
from aigtool.report.png import unclassified_mask, write_credibility_png, write_elevation_png

RES_M = 0.1
ORIGIN = (2.0, -1.0)
CRED_MIN = 0.25
NX, NY = 40, 30  # not square, so that a missing transpose shows


def world(ix: float, iy: float) -> tuple[float, float]:
    """World x, y of the centre of (fractional) cell [ix, iy]."""
    return ORIGIN[0] + (ix + 0.5) * RES_M, ORIGIN[1] + (iy + 0.5) * RES_M


def make_map() -> tuple[np.ndarray, np.ndarray]:
    """[ix, iy] map: NaN for ix < 10, low credibility for iy >= 22, a high block in a corner."""
    elev = np.full((NX, NY), 0.1)
    elev[30:, :10] = 0.6  # high block at large x, small y
    elev[:10, :] = np.nan
    cred = np.full((NX, NY), 0.9)
    cred[:, 22:] = 0.1
    cred[10:20, :22] = 0.3  # classified but barely credible
    return elev, cred


def render(kind: str, tmp_path: Path, **kw: Any) -> tuple[np.ndarray, Any, Any]:
    """Write the PNG and return its decoded pixels (H, W, 3) with the figure and axes."""
    elev, cred = make_map()
    args = dict(origin_xy_m=ORIGIN, resolution_m=RES_M, cred_min=CRED_MIN) | kw
    writer = write_elevation_png if kind == "elevation" else write_credibility_png
    path = writer(tmp_path / f"{kind}.png", elev, cred, **args)  # type: ignore[arg-type]
    fig, ax = png._map_figure(kind, elev, cred, path_xy_m=kw.get("path_xy_m"),  # type: ignore[arg-type]
                              title="", origin_xy_m=ORIGIN, resolution_m=RES_M,
                              cred_min=CRED_MIN)
    fig.canvas.draw()  # apply the layout, as savefig does
    pixels = matplotlib.image.imread(path)[:, :, :3]
    return pixels, fig, ax


def pixel(pixels: np.ndarray, ax: Any, x: float, y: float) -> np.ndarray:
    """RGB at world (x, y): display coordinates from the axes, rows counted from the top."""
    px, py = ax.transData.transform((x, y))
    return pixels[int(round(pixels.shape[0] - py)), int(round(px))]


def luminance(rgb: np.ndarray) -> float:
    return float(0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2])


def is_white(rgb: np.ndarray) -> bool:
    return bool(np.all(rgb > 0.99))


def png_chunks(data: bytes) -> list[bytes]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    out, pos = [], 8
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        out.append(data[pos + 4:pos + 8])
        pos += 12 + length
    return out


@pytest.mark.parametrize("kind", ["elevation", "credibility"])
def test_unclassified_cells_are_white_and_classified_are_not(kind: str, tmp_path: Path) -> None:
    pixels, _, ax = render(kind, tmp_path)
    assert is_white(pixel(pixels, ax, *world(9, 10)))  # NaN elevation (never seen)
    # seen but not credible (cred 0.1 < cred_min): grey, told apart from never seen
    grey = np.array(matplotlib.colors.to_rgb(png.NOT_CREDIBLE_COLOR))
    np.testing.assert_allclose(pixel(pixels, ax, *world(25, 26)), grey, atol=0.02)
    assert not is_white(pixel(pixels, ax, *world(25, 10)))  # classified, cred 0.9
    assert not is_white(pixel(pixels, ax, *world(15, 10)))  # classified, cred 0.3


def test_higher_cells_are_darker_and_x_is_right_y_is_up(tmp_path: Path) -> None:
    pixels, _, ax = render("elevation", tmp_path)
    high = pixel(pixels, ax, *world(35, 5))  # the block at large x, small y
    low_mirror = pixel(pixels, ax, *world(15, 5))  # same y, small x
    low_transposed = pixel(pixels, ax, *world(25, 15))
    assert luminance(high) < luminance(low_mirror) - 0.2
    assert luminance(high) < luminance(low_transposed) - 0.2
    # The lowest classified cells must not be mistaken for unclassified ones.
    assert not is_white(low_mirror)


def test_more_credible_cells_are_darker(tmp_path: Path) -> None:
    pixels, _, ax = render("credibility", tmp_path)
    credible = pixel(pixels, ax, *world(25, 10))  # 0.9
    barely = pixel(pixels, ax, *world(15, 10))  # 0.3
    assert luminance(credible) < luminance(barely) - 0.2


def test_robot_path_is_drawn_as_a_line(tmp_path: Path) -> None:
    y = world(0, 5)[1]
    path = np.array([[world(12, 0)[0], y], [world(38, 0)[0], y]])
    pixels, _, ax = render("credibility", tmp_path, path_xy_m=path)
    on_line = pixel(pixels, ax, world(25, 0)[0], y)
    assert on_line[0] > 0.6 and on_line[1] < 0.4 and on_line[2] < 0.4  # red
    off_line = pixel(pixels, ax, *world(25, 10))
    assert not (off_line[0] > 0.6 and off_line[1] < 0.4)


def test_axes_colour_bar_scale_bar_and_aspect(tmp_path: Path) -> None:
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    for kind, label in (("elevation", "elevation [m]"), ("credibility", "credibility")):
        _, fig, ax = render(kind, tmp_path)
        assert ax.get_xlabel() == "x [m] (odom)" and ax.get_ylabel() == "y [m] (odom)"
        assert ax.get_aspect() == 1.0
        # cropped to the seen cells (ix >= 10) plus the margin, within the map
        assert ax.get_xlim() == pytest.approx((ORIGIN[0] + 10 * RES_M - png.CROP_MARGIN_M,
                                               ORIGIN[0] + NX * RES_M))
        assert ax.get_ylim() == pytest.approx((ORIGIN[1], ORIGIN[1] + NY * RES_M))
        (cax,) = ax.child_axes
        assert cax.get_ylabel() == label
        bars = [a for a in ax.artists if isinstance(a, AnchoredSizeBar)]
        assert len(bars) == 1
        assert bars[0].txt_label.get_text() == "50 cm"  # 4 m wide map: about a fifth


def test_nice_scale_bar_lengths() -> None:
    assert png._nice_length(4.0) == pytest.approx(0.5)
    assert png._nice_length(10.0) == pytest.approx(2.0)
    assert png._nice_length(30.0) == pytest.approx(5.0)
    assert png._nice_length(0.35) == pytest.approx(0.05)
    assert png._length_label(0.05) == "5 cm" and png._length_label(2.0) == "2 m"


def test_bytes_are_deterministic_and_carry_no_metadata(tmp_path: Path) -> None:
    elev, cred = make_map()
    kw = dict(origin_xy_m=ORIGIN, resolution_m=RES_M, cred_min=CRED_MIN,
              path_xy_m=[[2.5, 0.0], [5.0, 1.0]], title="run 1")
    a = write_elevation_png(tmp_path / "a.png", elev, cred, **kw).read_bytes()  # type: ignore[arg-type]
    b = write_elevation_png(tmp_path / "b.png", elev, cred, **kw).read_bytes()  # type: ignore[arg-type]
    assert a == b
    # No tEXt/iTXt/zTXt (Software, ...) and no tIME chunk.
    assert set(png_chunks(a)) <= {b"IHDR", b"pHYs", b"IDAT", b"IEND"}
    width, height = struct.unpack(">II", a[16:24])
    # the width is fixed; the height follows the cropped map (here widened by the path)
    assert width == round(png.FIGSIZE_IN[0] * png.DPI)
    assert round(png.MIN_HEIGHT_IN * png.DPI) <= height <= round(png.FIGSIZE_IN[1] * png.DPI)


def test_a_users_matplotlibrc_does_not_change_the_bytes(tmp_path: Path) -> None:
    elev, cred = make_map()
    kw = dict(origin_xy_m=ORIGIN, resolution_m=RES_M, cred_min=CRED_MIN)
    plain = write_credibility_png(tmp_path / "a.png", elev, cred, **kw).read_bytes()  # type: ignore[arg-type]
    with matplotlib.rc_context({"axes.facecolor": "red", "font.size": 23.0, "image.cmap": "jet",
                                "lines.linewidth": 7.0, "savefig.dpi": 37}):
        styled = write_credibility_png(tmp_path / "b.png", elev, cred, **kw).read_bytes()  # type: ignore[arg-type]
        assert matplotlib.rcParams["axes.facecolor"] == "red"  # restored afterwards
    assert plain == styled


def test_unclassified_mask() -> None:
    mask = unclassified_mask([[np.nan, 0.0, 1.0, 1.0]], [[1.0, 0.5, 0.1, np.nan]], 0.25)
    assert mask.tolist() == [[True, False, True, True]]


def test_empty_and_all_unclassified_maps_still_give_a_picture(tmp_path: Path) -> None:
    kw = dict(origin_xy_m=ORIGIN, resolution_m=RES_M, cred_min=CRED_MIN)
    path = write_elevation_png(tmp_path / "e.png", np.zeros((0, 0)), np.zeros((0, 0)), **kw)  # type: ignore[arg-type]
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    nan = np.full((5, 5), np.nan)
    path = write_credibility_png(tmp_path / "n.png", nan, np.zeros((5, 5)), **kw)  # type: ignore[arg-type]
    assert matplotlib.image.imread(path).shape[:2] == (600, 700)


def test_existing_file_needs_force(tmp_path: Path) -> None:
    elev, cred = make_map()
    kw = dict(origin_xy_m=ORIGIN, resolution_m=RES_M, cred_min=CRED_MIN)
    (tmp_path / "a.png").write_bytes(b"old")
    with pytest.raises(OutputError, match="exists; use --force"):
        write_elevation_png(tmp_path / "a.png", elev, cred, **kw)  # type: ignore[arg-type]
    assert (tmp_path / "a.png").read_bytes() == b"old"
    write_elevation_png(tmp_path / "a.png", elev, cred, force=True, **kw)  # type: ignore[arg-type]
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("args", "message"), [
    ({"elevation_m": np.zeros(3)}, "elevation_m must be a 2-D array indexed"),
    ({"cred": np.zeros((2, 2))}, r"cred must have the shape of elevation_m \(40, 30\)"),
    ({"origin_xy_m": (1.0,)}, "origin_xy_m must be two finite numbers"),
    ({"resolution_m": 0.0}, "resolution_m must be a positive number"),
    ({"cred_min": 1.5}, r"cred_min must be in \[0, 1\]"),
    ({"path_xy_m": np.zeros((4, 3))}, r"path_xy_m must have shape \(M, 2\)"),
])
def test_bad_arguments_name_the_parameter(args: dict, message: str, tmp_path: Path) -> None:
    elev, cred = make_map()
    call = dict(elevation_m=elev, cred=cred, origin_xy_m=ORIGIN, resolution_m=RES_M,
                cred_min=CRED_MIN) | args
    with pytest.raises(ValueError, match=message):
        write_elevation_png(tmp_path / "x.png", **call)
    assert not (tmp_path / "x.png").exists()


def test_importing_the_module_does_not_import_matplotlib() -> None:
    code = "import sys, aigtool.report.png; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_one_outlier_cell_does_not_stretch_the_elevation_colours() -> None:
    # 98 % of the heights in -0.26..+0.135 m and one cell at -0.9 m (the outdoor scene).
    rng = np.random.default_rng(3)
    elev = rng.uniform(-0.26, 0.135, (40, 40))
    elev[5, 5] = -0.9
    cred = np.full_like(elev, 0.8)
    fig, ax = png._map_figure("elevation", elev, cred, origin_xy_m=(0.0, 0.0),
                              resolution_m=0.05, cred_min=0.1, path_xy_m=None, title="")
    norm = ax.images[0].norm
    assert -0.27 < norm.vmin < -0.25 and 0.12 < norm.vmax < 0.14
    cbar = ax.images[0].colorbar
    assert cbar.extend in ("min", "both")
    assert "percentile" in cbar.ax.get_ylabel()
    lo, hi, extend = png.elevation_colour_range(np.linspace(0.0, 0.1, 5))
    assert (lo, hi, extend) == (pytest.approx(0.001), pytest.approx(0.099), "both")
    assert png.elevation_colour_range(np.r_[np.zeros(200), 0.08])[:2] == (0.0, 0.08)


def test_axes_name_the_world_frame_and_a_still_sensor_has_no_path(tmp_path: Path) -> None:
    elev, cred = make_map()
    fig, ax = png._map_figure("elevation", elev, cred, origin_xy_m=ORIGIN, resolution_m=RES_M,
                              cred_min=CRED_MIN, title="", frame="unit_base",
                              path_xy_m=[[3.0, 0.0], [3.0 + RES_M / 3, 0.0]])
    assert ax.get_xlabel() == "x [m] (unit_base)" and ax.get_ylabel() == "y [m] (unit_base)"
    assert not ax.lines  # a path within one cell is no path
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["never seen", f"seen, credibility < {CRED_MIN:g}",
                      "classified (colour bar)"]
    fig, ax = png._map_figure("elevation", elev, cred, origin_xy_m=ORIGIN, resolution_m=RES_M,
                              cred_min=CRED_MIN, title="", path_xy_m=[[1.0, 0.0], [3.0, 0.0]])
    assert [t.get_text() for t in fig.legends[0].get_texts()][-1] == "robot path"
    # the view holds the whole path, beyond the map (which starts at x = 2)
    assert ax.get_xlim()[0] == pytest.approx(1.0 - png.CROP_MARGIN_M)
