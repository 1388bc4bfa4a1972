"""The Python API: aigtool.open_build and aigtool.build."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import aigtool
from aigtool.config import Config
from aigtool.errors import AigtoolError
from aigtool.report.decisions import COLUMNS, read_decisions_csv
from aigtool.report.diff import map_raster
from aigtool.report.files import load_map

REPO = Path(__file__).resolve().parents[2]


def test_import_aigtool_is_cheap() -> None:
    code = ("import sys, aigtool; heavy = [m for m in ('numpy', 'pandas', 'click', 'numba', "
            "'matplotlib', 'mcap', 'rosbags') if m in sys.modules]; print(heavy); "
            "assert callable(aigtool.open_build)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True, env={"PYTHONPATH": str(REPO)})
    assert out.stdout.strip().startswith("[]"), out.stdout


def test_open_build_arrays_equal_those_in_map_aig(walk_build: tuple[Path, Path]) -> None:
    build = walk_build[0]
    b = aigtool.open_build(build)
    layers, meta = load_map(build / "map.aig")
    assert sorted(b.layers) == sorted(layers)
    for name, arr in layers.items():
        assert b.layers[name].dtype == arr.dtype
        np.testing.assert_array_equal(b.layers[name], arr)
    assert b.meta == meta
    raster = map_raster(layers, meta)
    np.testing.assert_array_equal(b.maps["elevation_m"], raster.elevation_m)
    np.testing.assert_array_equal(b.maps["credibility"], raster.credibility)
    np.testing.assert_array_equal(b.maps["t_ns"], raster.t_ns)
    g = b.geometry
    assert (g.gx0, g.gy0, g.resolution_m, g.shape) == \
        (raster.gx0, raster.gy0, raster.resolution_m, raster.elevation_m.shape)
    classified = np.isfinite(raster.elevation_m) & (raster.credibility >= b.cred_min)
    np.testing.assert_array_equal(b.maps["classified"], classified)
    assert int(classified.sum()) == b.summary["map"]["cells_classified"]
    # a cell by its world position
    ix, iy = np.argwhere(classified)[0]
    x, y = g.x_m()[ix], g.y_m()[iy]
    assert g.cell_of(x, y) == (ix, iy)


def test_decisions_are_a_dataframe_of_decisions_csv(walk_build: tuple[Path, Path]) -> None:
    b = aigtool.open_build(walk_build[0])
    rows = read_decisions_csv(walk_build[0] / "decisions.csv")
    assert list(b.decisions.columns) == list(COLUMNS)
    assert len(b.decisions) == len(rows) > 0
    assert b.decisions["leg"].tolist() == [r["leg"] for r in rows]
    np.testing.assert_array_equal(b.decisions["cred_L"].to_numpy(),
                                  [r["cred_L"] for r in rows])


def test_build_from_python_is_the_cli_build(walk_build: tuple[Path, Path], tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    build, sim = walk_build
    monkeypatch.chdir(tmp_path)  # aigtool-out/latest stays in the temporary directory
    b = aigtool.build(sim / "parcours.mcap", config=Config(), out=tmp_path / "py")
    assert isinstance(b, aigtool.Build)
    for name in ("map.aig", "decisions.csv", "footholds.aig", "elevation.png"):
        assert (tmp_path / "py" / name).read_bytes() == (build / name).read_bytes(), name
    with pytest.raises(AigtoolError, match="exists"):
        aigtool.build(sim / "parcours.mcap", out=tmp_path / "py")


def test_open_build_of_a_non_build_says_so(tmp_path: Path) -> None:
    with pytest.raises(AigtoolError, match="not a build directory"):
        aigtool.open_build(tmp_path)
    with pytest.raises(AigtoolError, match="no such build directory"):
        aigtool.open_build(tmp_path / "missing")


@pytest.mark.parametrize("module", ["aigtool.report.openbuild", "aigtool.report.buildview",
                                    "aigtool.report.foxglove", "aigtool.report.foxglove_schemas",
                                    "aigtool.report.gridmap_msg", "aigtool.api"])
def test_docstring_examples_run(module: str) -> None:
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
