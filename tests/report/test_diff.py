"""aigtool.report.diff: what two maps' differences are, counted and located exactly."""

from __future__ import annotations

import copy
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.errors import MapFileError
from aigtool.report.diff import (
    DEFAULT_TOL_CRED,
    DEFAULT_TOL_HEIGHT_M,
    compare_maps,
    diff_files,
    format_summary,
    map_raster,
    resolve_map_path,
    write_diff_png,
)
from aigtool.report.files import save_map

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
Maps = tuple[dict[str, Any], dict[str, Any]]


def clone(m: Maps) -> Maps:
    return {k: v.copy() for k, v in m[0].items()}, copy.deepcopy(m[1])


def global_cell(layers: dict[str, Any], gx: int, gy: int) -> tuple[int, int, int]:
    """Return (tile k, i, j) of global cell (gx, gy) in tiles of 8."""
    keys = [tuple(int(v) for v in row) for row in layers["global/tile_index"]]
    return keys.index((gx // 8, gy // 8)), gx % 8, gy % 8


def test_defaults_are_stated() -> None:
    assert DEFAULT_TOL_HEIGHT_M == 1e-3
    assert DEFAULT_TOL_CRED == 1e-3


def test_equal_maps(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    d = compare_maps(*a, *clone(a))
    assert d.equal
    assert d.map2d is not None and d.map2d.n_differ == 0
    assert d.map2d.n_compared == 100 + 16  # window columns + the global patch
    assert d.map3d is not None and d.map3d.n_compared == 10 * 10 * 20
    assert compare_maps(*a, *clone(a), exact=True).equal
    assert format_summary(d).splitlines()[2].startswith("equal")


def test_one_cell_5mm_higher_is_counted_and_located(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    k, i, j = global_cell(b[0], -4, -3)
    b[0]["global/elevation_m"][k, i, j] += np.float32(0.005)
    d = compare_maps(*a, *b, tol_height_m=0.001)
    assert not d.equal
    m2 = d.map2d
    assert m2 is not None
    assert (m2.n_differ, m2.n_height, m2.n_a_only, m2.n_b_only, m2.n_cred) == (1, 1, 0, 0, 0)
    assert m2.max_height_m == pytest.approx(0.005, abs=1e-6)
    assert m2.max_height_at_m == pytest.approx((-3.5 * 0.05, -2.5 * 0.05))
    assert d.map3d is not None and d.map3d.n_differ == 0
    text = format_summary(d)
    assert "1 of 116 defined cells differ" in text
    assert "5.000 mm at x=-0.175 y=-0.125 m" in text
    # the same change within a 1 cm tolerance
    assert compare_maps(*a, *b, tol_height_m=0.01).equal


def test_within_tolerance_is_equal(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    b[0]["global/elevation_m"] += np.float32(0.0005)
    b[0]["base/cred"] += np.float32(0.0005)
    b[0]["base/occ"] -= np.float32(0.0005)
    assert compare_maps(*a, *b).equal
    assert not compare_maps(*a, *b, exact=True).equal


def test_base_surface_one_cell_up(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    # column (3, 4): the floor moves from z cell 2 to z cell 3 (window index 7 -> 8)
    b[0]["base/occ"][3, 4, 7] = 0.5
    b[0]["base/occ"][3, 4, 8] = 0.9
    d = compare_maps(*a, *b)
    assert d.map2d is not None and d.map2d.n_height == 1
    assert d.map2d.max_height_m == pytest.approx(0.01)
    assert d.map2d.max_height_at_m == pytest.approx((3.5 * 0.05, 4.5 * 0.05))
    assert d.map2d.max_height_ab_m == pytest.approx((0.025, 0.035))
    assert d.map3d is not None and d.map3d.n_differ == 2
    occ = d.map3d.fields[0]
    assert occ.name == "occ" and occ.n_cells == 2 and occ.max_abs == pytest.approx(0.4)
    assert occ.at_m == pytest.approx((0.175, 0.225, 0.025))
    assert d.map3d.column_counts[3, 4] == 2 and d.map3d.column_counts.sum() == 2


def test_defined_in_one_map_only(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    k, i, j = global_cell(b[0], -6, -6)
    b[0]["global/elevation_m"][k, i, j] = np.nan
    b[0]["global/credibility"][k, i, j] = 0.0
    d = compare_maps(*a, *b, tol_cred=1.0)
    assert d.map2d is not None
    assert (d.map2d.n_differ, d.map2d.n_a_only, d.map2d.n_b_only) == (1, 1, 0)
    assert d.map2d.first_mismatch_at_m == pytest.approx((-0.275, -0.275))
    d = compare_maps(*b, *a, tol_cred=1.0)
    assert d.map2d is not None and (d.map2d.n_a_only, d.map2d.n_b_only) == (0, 1)


def test_exact_catches_what_tolerances_ignore(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    for name, value in (("base/count", 4), ("base/sensor_mask", 3),
                        ("base/t_last_ns", 6_000_000_000)):
        b = clone(a)
        b[0][name][1, 2, 7] = value
        assert compare_maps(*a, *b).equal, name
        d = compare_maps(*a, *b, exact=True)
        assert not d.equal
        assert d.map3d is not None and d.map3d.n_differ == 1
        field = next(f for f in d.map3d.fields if f.name == name.split("/")[1])
        assert field.n_cells == 1 and field.at_m == pytest.approx((0.075, 0.125, 0.025))
        assert d.layers == (f"{name}: 1 of 2000 elements differ",)


def test_exact_sees_nan_payload_and_signed_zero(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    k, i, j = global_cell(b[0], -1, -1)  # an undefined cell of the patch's tile: NaN, cred 0
    b[0]["global/elevation_m"].view(np.uint32)[k, i, j] = 0x7FC00001
    b[0]["global/credibility"][k, i, j] = -0.0
    assert compare_maps(*a, *b).equal
    assert compare_maps(*a, *b, exact=True).layers == (
        "global/credibility: 1 of 64 elements differ",
        "global/elevation_m: 1 of 64 elements differ")


def test_meta_and_provenance(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    b[1]["provenance"]["input_sha256"] = "f" * 64
    assert compare_maps(*a, *b).equal
    assert compare_maps(*a, *b, exact=True).equal
    d = compare_maps(*a, *b, provenance=True)
    assert not d.equal and d.meta == (f"provenance.input_sha256: {'0' * 64!r} vs {'f' * 64!r}",)
    b = clone(a)
    b[1]["base"]["grid"]["cred_min"] = 0.3
    assert compare_maps(*a, *b).equal
    assert compare_maps(*a, *b, exact=True).meta == ("base.grid.cred_min: 0.25 vs 0.3",)


def test_shifted_window_is_a_geometry_difference(small_map: Callable[..., Maps]) -> None:
    a, b = small_map(), small_map(origin_index=(2, 0, -5))
    d = compare_maps(*a, *b)
    assert not d.equal
    assert d.geometry == ("base map window origin (cell index) [0, 0, -5] vs [2, 0, -5]",)
    assert d.map3d is not None
    assert d.map3d.n_compared == 12 * 10 * 20  # the union of both windows
    # floor cells of columns x = 0, 1 (only A) and x = 10, 11 (only B) differ in occ and cred
    assert d.map3d.n_differ == 4 * 10
    assert d.map2d is not None and (d.map2d.n_a_only, d.map2d.n_b_only) == (20, 20)


def test_other_resolution_is_a_difference_not_an_error(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    b[1]["global"]["resolution_m"] = 0.1
    b[1]["base"]["resolution_m"] = [0.1, 0.1, 0.01]
    d = compare_maps(*a, *b)
    assert not d.equal and d.map2d is None and d.map3d is None
    assert d.geometry[0] == "2D resolution 0.05 m vs 0.1 m: cells not compared"
    assert "3D cells not compared" in d.geometry[1]


def test_far_apart_maps_are_different_uncompared(small_map: Callable[..., Maps]) -> None:
    a, b = small_map(), small_map(origin_index=(2_000_000, 2_000_000, -5))  # 100 km
    d = compare_maps(*a, *b)
    assert not d.equal and d.map2d is None and d.map3d is None
    assert d.geometry[0].startswith("2D maps too far apart")
    assert d.geometry[-1].startswith("base map windows too far apart")


def test_missing_base_map_is_skipped(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    for name in [n for n in b[0] if n.startswith("base/")]:
        del b[0][name]
    d = compare_maps(*a, *b)
    assert d.map3d is None and d.notes == ("base map only in A: 3D layers not compared",)
    assert d.map2d is not None and d.map2d.n_a_only == 100  # the window's floor is A's only


def test_bad_tolerance() -> None:
    with pytest.raises(ValueError, match="tol_height_m must be a finite number >= 0"):
        compare_maps({}, {}, {}, {}, tol_height_m=-1.0)


def test_inconsistent_layers_name_the_map(small_map: Callable[..., Maps]) -> None:
    a = small_map()
    b = clone(a)
    b[0]["base/occ"] = b[0]["base/occ"][:, :, :5]
    with pytest.raises(MapFileError, match=r"^b\.aig: layer 'base/occ' expected shape"):
        compare_maps(*a, *b, b_name="b.aig")


@settings(max_examples=25, deadline=None)
@given(changes=st.lists(st.tuples(st.integers(0, 9), st.integers(0, 9), st.integers(0, 19),
                                  st.floats(0.0, 1.0, width=32)), max_size=6))
def test_counts_are_symmetric(small_map: Callable[..., Maps],
                              changes: list[tuple[int, int, int, float]]) -> None:
    a = small_map()
    b = clone(a)
    for i, j, k, v in changes:
        b[0]["base/occ"][i, j, k] = v
    ab, ba = compare_maps(*a, *b), compare_maps(*b, *a)
    assert ab.map2d is not None and ba.map2d is not None
    assert ab.map2d.n_differ == ba.map2d.n_differ
    assert ab.map2d.max_height_m == ba.map2d.max_height_m
    assert ab.map3d is not None and ba.map3d is not None
    assert ab.map3d.n_differ == ba.map3d.n_differ
    changed = {(i, j, k) for i, j, k, v in changes
               if abs(v - float(a[0]["base/occ"][i, j, k])) > DEFAULT_TOL_CRED}
    assert ab.map3d.n_differ == len(changed)
    assert ab.equal == (not changed)


def test_resolve_map_path(tmp_path: Path, small_map: Callable[..., Maps]) -> None:
    with pytest.raises(MapFileError, match="no map.aig in this directory"):
        resolve_map_path(tmp_path)
    with pytest.raises(MapFileError, match="no such map file or build directory"):
        resolve_map_path(tmp_path / "nope")
    save_map(tmp_path / "map.aig", *small_map(), force=False)
    assert resolve_map_path(tmp_path) == tmp_path / "map.aig"
    d = diff_files(tmp_path, tmp_path / "map.aig")
    assert d.equal and d.a_name == str(tmp_path / "map.aig")


def test_png_is_deterministic(tmp_path: Path, small_map: Callable[..., Maps]) -> None:
    import matplotlib.image

    a = small_map()
    b = clone(a)
    b[0]["base/occ"][3, 4, 7] = 0.5
    d = compare_maps(*a, *b)
    p1 = write_diff_png(tmp_path / "d1.png", d)
    p2 = write_diff_png(tmp_path / "d2.png", compare_maps(*a, *b))
    assert p1.read_bytes() == p2.read_bytes()
    assert p1.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(io.BytesIO(p1.read_bytes()), format="png")
    assert img.shape[0] == 600 and img.shape[1] == 1300
    assert b"tEXt" not in p1.read_bytes()  # no Software key, no time stamp
    from aigtool.errors import OutputError
    with pytest.raises(OutputError, match="exists; use --force"):
        write_diff_png(p1, d)


@pytest.mark.parametrize("name", ["parcours", "outdoor"])
def test_map_raster_matches_combined_raster(name: str) -> None:
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.globalmap import GlobalMap, combined_raster
    from aigtool.report.files import load_map

    path = GOLDEN / f"{name}.aig"
    if not path.is_file():
        pytest.skip(f"{path} missing (pytest --update-golden)")
    layers, meta = load_map(path)
    gmap = GlobalMap.from_layers(layers, meta)
    want = combined_raster(gmap, BaseMap.from_layers(layers, meta, global_map=gmap))
    got = map_raster(layers, meta)
    assert (got.gx0, got.gy0, got.resolution_m) == (want.gx0, want.gy0, want.resolution_m)
    assert got.elevation_m.tobytes() == want.elevation_m.tobytes()
    assert got.credibility.tobytes() == want.credibility.tobytes()
    assert np.array_equal(got.t_ns, want.t_ns)
    assert np.isfinite(got.elevation_m).sum() > 500


def test_picture_marks_cells_classified_in_one_map_and_names_the_logs(
        tmp_path: Path, small_map: Callable[..., Maps]) -> None:
    import json

    from aigtool.report.diff.picture import diff_title

    a = small_map()
    b = clone(a)
    for gx, gy in ((-6, -6), (-5, -6), (-6, -5)):
        k, i, j = global_cell(b[0], gx, gy)
        b[0]["global/credibility"][k, i, j] = 0.1  # seen by both, below cred_min in B only
    d = compare_maps(*a, *b)
    m2 = d.map2d
    assert m2 is not None and m2.cred_min_ab == (0.25, 0.25)
    change = (m2.classified_a != m2.classified_b) & (m2.kind >= 1) & (m2.kind <= 3)
    assert int(change.sum()) == 3
    assert diff_title(d).startswith("aigtool diff: different\nA ")
    # beside a build's summary.json, the title names the log and its duration
    for name, log in (("a", "left.mcap"), ("b", "right.bag")):
        (tmp_path / name).mkdir()
        save_map(tmp_path / name / "map.aig", *(a if name == "a" else b), force=False)
        (tmp_path / name / "summary.json").write_text(
            json.dumps({"log": {"path": f"logs/{log}", "duration_s": 12.4}}))
    d = diff_files(tmp_path / "a", tmp_path / "b")
    title = diff_title(d)
    assert "A left.mcap, 12 s | B right.bag, 12 s, mapped " in title, title
    out = write_diff_png(tmp_path / "d.png", d, frame="unit_base")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
