"""Reading surveys (CSV, PLY, mesh, LAS/LAZ) and rasterising them on the map's grid."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.errors import AigtoolError
from aigtool.report.survey import (
    SurveyError,
    las_units_m,
    rasterise_survey,
    read_survey,
    sample_mesh,
    survey_cells,
)

RES = 0.05


@pytest.fixture
def shared_terrain() -> Path:
    d = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "terrain"
    if not d.is_dir():
        pytest.skip("../shared/realdata/terrain is absent")
    return d


# ---------------------------------------------------------------- rasterising

def test_median_per_cell_and_nan_elsewhere() -> None:
    pts = np.array([[0.01, 0.01, 0.0], [0.02, 0.03, 1.0], [0.04, 0.04, 10.0],  # cell (0, 0)
                    [0.06, 0.01, 2.0], [0.07, 0.02, 4.0],  # cell (1, 0): even count
                    [-0.01, -0.01, 7.0]])  # cell (-1, -1)
    z = rasterise_survey(pts, RES, -1, -1, 3, 3)
    assert z[1, 1] == 1.0
    assert z[2, 1] == 3.0
    assert z[0, 0] == 7.0
    assert np.isnan(z[2, 2]) and np.isnan(z[0, 2])
    assert np.count_nonzero(np.isfinite(z)) == 3


def test_points_outside_the_box_are_ignored() -> None:
    pts = np.array([[10.0, 10.0, 5.0], [0.01, 0.01, 1.0]])
    z = rasterise_survey(pts, RES, 0, 0, 2, 2)
    assert z[0, 0] == 1.0 and np.count_nonzero(np.isfinite(z)) == 1


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-1, 1)),
                min_size=1, max_size=60), st.integers(0, 2**32 - 1))
def test_cell_median_lies_within_its_points_and_ignores_order(pts: list, seed: int) -> None:
    p = np.array(pts, dtype=np.float64)
    cells, z = survey_cells(p, RES)
    cells2, z2 = survey_cells(p[np.random.default_rng(seed).permutation(len(p))], RES)
    np.testing.assert_array_equal(cells, cells2)
    np.testing.assert_array_equal(z, z2)
    g = np.floor(p[:, :2] / RES).astype(np.int64)
    for (gx, gy), m in zip(cells, z, strict=True):
        mine = p[(g[:, 0] == gx) & (g[:, 1] == gy), 2]
        assert mine.min() <= m <= mine.max()
        assert m == pytest.approx(float(np.median(mine)))


# ---------------------------------------------------------------- CSV

def test_csv_reads_xyz_and_ignores_other_columns(tmp_path: Path) -> None:
    f = tmp_path / "s.csv"
    f.write_text("x, y, z,intensity\n0.01,0.02,0.5,3\n1,2,3,4\n")
    s = read_survey(f)
    assert s.kind == "csv" and s.n_read == 2
    np.testing.assert_array_equal(s.points_m, [[0.01, 0.02, 0.5], [1, 2, 3]])
    assert "assumed" in s.units


def test_csv_without_z_names_the_file(tmp_path: Path) -> None:
    f = tmp_path / "s.csv"
    f.write_text("x,y,h\n0,0,0\n")
    with pytest.raises(SurveyError, match=r"s\.csv: expected columns x, y, z.*found x, y, h"):
        read_survey(f)


def test_csv_bad_number_names_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "s.csv"
    f.write_text("x,y,z\n0,0,0\n1,1,oops\n")
    with pytest.raises(SurveyError, match=r"s\.csv: line 3, column z: expected a number, "
                                          r"found 'oops'"):
        read_survey(f)


def test_missing_unknown_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(SurveyError, match=r"nope\.ply: no such survey file"):
        read_survey(tmp_path / "nope.ply")
    (tmp_path / "a.tif").write_bytes(b"II*\0")
    with pytest.raises(SurveyError, match=r"a\.tif: unknown survey format '\.tif'"):
        read_survey(tmp_path / "a.tif")
    (tmp_path / "e.csv").write_text("")
    with pytest.raises(AigtoolError, match=r"e\.csv: not a CSV table"):
        read_survey(tmp_path / "e.csv")


# ---------------------------------------------------------------- open3d formats

def test_ascii_ply_point_cloud(tmp_path: Path) -> None:
    f = tmp_path / "s.ply"
    f.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0.25\n1 0.5 0.75\n")
    s = read_survey(f)
    assert s.kind == "point cloud"
    np.testing.assert_allclose(s.points_m, [[0, 0, 0.25], [1, 0.5, 0.75]])


def test_garbage_ply_is_one_clean_error(tmp_path: Path) -> None:
    f = tmp_path / "bad.ply"
    f.write_bytes(b"\x00\x01garbage")
    with pytest.raises(SurveyError, match=r"bad\.ply: not a PLY file: expected 'ply' at byte 0"):
        read_survey(f)


def test_mesh_is_sampled_so_every_cell_is_covered(tmp_path: Path) -> None:
    # one 1 x 1 m square at z = 0.1 from two triangles: its vertices alone hit only 4 cells
    f = tmp_path / "square.obj"
    f.write_text("v 0 0 0.1\nv 1 0 0.1\nv 1 1 0.1\nv 0 1 0.1\nf 1 2 3\nf 1 3 4\n")
    s = read_survey(f, sample_spacing_m=RES / 2)
    assert s.kind == "mesh" and s.n_read == 4
    z = rasterise_survey(s.points_m, RES, 0, 0, 20, 20)
    assert np.all(z == pytest.approx(0.1))


def test_sample_mesh_rejects_bad_indices() -> None:
    with pytest.raises(SurveyError, match="refers to vertex 5"):
        sample_mesh(np.zeros((3, 3)), [[0, 1, 5]], 0.1)


# ---------------------------------------------------------------- LAS / LAZ

def _write_las(path: Path, classes: list[int]) -> None:
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.zeros(3)
    las = laspy.LasData(header)
    n = len(classes)
    las.x = np.arange(n) * 0.1
    las.y = np.zeros(n)
    las.z = np.arange(n) * 0.01
    las.classification = np.array(classes, dtype=np.uint8)
    las.write(path)


def test_las_keeps_ground_points_when_classified(tmp_path: Path) -> None:
    f = tmp_path / "g.las"
    _write_las(f, [2, 1, 2, 5])
    s = read_survey(f)
    assert s.kind == "las" and s.n_read == 4
    np.testing.assert_allclose(s.points_m[:, 0], [0.0, 0.2])
    assert "2 of 4 points are ground" in s.units and "assumed" in s.units


def test_las_unclassified_keeps_all(tmp_path: Path) -> None:
    f = tmp_path / "u.laz"
    _write_las(f, [1, 1, 0])
    assert len(read_survey(f).points_m) == 3


def test_corrupt_las_names_the_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.las"
    f.write_bytes(b"LASF" + b"\0" * 10)
    with pytest.raises(SurveyError, match=r"bad\.las: not a readable LAS/LAZ file"):
        read_survey(f)


def _key(key_id: int, value: int) -> SimpleNamespace:
    return SimpleNamespace(id=key_id, tiff_tag_location=0, value_offset=value)


def test_las_units_from_geokeys_and_wkt() -> None:
    feet = SimpleNamespace(vlrs=[SimpleNamespace(geo_keys=[_key(3076, 9002)])])
    xy, z, note = las_units_m(feet)
    assert xy == z == 0.3048 and "international foot" in note
    us = SimpleNamespace(vlrs=[SimpleNamespace(geo_keys=[_key(3076, 9003), _key(4099, 9001)])])
    xy, z, _ = las_units_m(us)
    assert xy == pytest.approx(1200 / 3937) and z == 1.0
    wkt = SimpleNamespace(vlrs=[SimpleNamespace(string='PROJCS["x",GEOGCS["g",UNIT["degree",'
                                                '0.0174]],UNIT["US survey foot",0.3048006]]')])
    xy, z, note = las_units_m(wkt)
    assert xy == z == 0.3048006 and "WKT" in note
    assert las_units_m(SimpleNamespace(vlrs=[]))[:2] == (1.0, 1.0)
    odd = SimpleNamespace(vlrs=[SimpleNamespace(geo_keys=[_key(3076, 9999)])])
    with pytest.raises(SurveyError, match="EPSG 9999"):
        las_units_m(odd, source="f.las")


def test_shared_real_surveys_load(shared_terrain: Path) -> None:
    autzen = read_survey(shared_terrain / "laspy_autzen_trim.laz")
    # Autzen is in international feet (GeoKey 3076 = 9002): ~406-520 ft is ~124-159 m
    assert "international foot" in autzen.units
    assert 100 < autzen.points_m[:, 2].min() and autzen.points_m[:, 2].max() < 170
    assert len(autzen.points_m) == 26107  # class 2 only
    for name in ("laspy_simple.las", "laspy_simple.laz"):
        s = read_survey(shared_terrain / name)
        assert len(s.points_m) == 276 and "assumed" in s.units
        assert math.isfinite(float(s.points_m.sum()))
    cells, z = survey_cells(autzen.points_m, RES)
    assert len(cells) == len(z) > 1000
