"""`aigtool diff` as a CI job runs it: exit codes 0 / 1 / 2, the summary, the error line, --png."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from aigtool.cli import cli
from aigtool.report.files import save_map

Maps = tuple[dict[str, Any], dict[str, Any]]


def run(*args: str | Path) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, ["diff", *map(str, args)], catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture
def maps(tmp_path: Path, small_map: Callable[..., Maps]) -> dict[str, Path]:
    """a.aig, a copy, a map with one global cell 5 mm higher, one with a count changed."""
    layers, meta = small_map()
    out = {"a": save_map(tmp_path / "a.aig", layers, meta, force=False),
           "same": save_map(tmp_path / "same.aig", layers, meta, force=False)}
    higher = {k: v.copy() for k, v in layers.items()}
    keys = [tuple(int(v) for v in row) for row in higher["global/tile_index"]]
    higher["global/elevation_m"][keys.index((-1, -1)), 4, 5] += np.float32(0.005)  # cell (-4, -3)
    out["higher"] = save_map(tmp_path / "higher.aig", higher, copy.deepcopy(meta), force=False)
    counted = {k: v.copy() for k, v in layers.items()}
    counted["base/count"][1, 2, 7] += 1
    out["counted"] = save_map(tmp_path / "counted.aig", counted, meta, force=False)
    return out


def test_equal_maps_exit_0(maps: dict[str, Path]) -> None:
    code, out, err = run(maps["a"], maps["same"])
    assert (code, err) == (0, "")
    assert out.splitlines()[:3] == [f"A: {maps['a']}", f"B: {maps['same']}",
                                    "equal (tolerance: height 1.000 mm, credibility/occupancy "
                                    "0.001)"]


def test_one_cell_5mm_with_1mm_tolerance_exit_1(maps: dict[str, Path]) -> None:
    code, out, err = run(maps["a"], maps["higher"], "--tol-height", "0.001")
    assert (code, err) == (1, "")
    assert out.splitlines()[2].startswith("DIFFERENT")
    assert "2D map: 1 of 116 defined cells differ" in out
    assert ("height:      1 cell beyond tolerance, largest |B-A| 5.000 mm at x=-0.175 "
            "y=-0.125 m") in out
    assert "3D base map: 0 of 2000 cells differ" in out


def test_within_tolerance_exit_0(maps: dict[str, Path]) -> None:
    code, out, _ = run(maps["a"], maps["higher"], "--tol-height", "0.01")
    assert code == 0 and "equal" in out.splitlines()[2]


@pytest.mark.parametrize("cut", [0, 10, 100, -1])
def test_truncated_file_exit_2_one_line(maps: dict[str, Path], tmp_path: Path, cut: int) -> None:
    data = maps["a"].read_bytes()
    bad = tmp_path / "bad.aig"
    bad.write_bytes(data[:cut] if cut >= 0 else data[:-1])
    code, out, err = run(maps["a"], bad)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1
    assert err.startswith(f"Error: {bad}: ")


def test_corrupt_byte_exit_2(maps: dict[str, Path], tmp_path: Path) -> None:
    data = bytearray(maps["a"].read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "flipped.aig"
    bad.write_bytes(bytes(data))
    code, _, err = run(bad, maps["a"])
    assert code == 2
    assert err.splitlines() == [err.strip()]
    assert err.startswith(f"Error: {bad}: checksum mismatch")


def test_directory_without_map_exit_2(maps: dict[str, Path], tmp_path: Path) -> None:
    empty = tmp_path / "build"
    empty.mkdir()
    code, _, err = run(empty, maps["a"])
    assert code == 2
    assert err == (f"Error: {empty}: no map.aig in this directory (expected an .aig file or a "
                   f"build directory of `aigtool build`)\n")
    code, _, err = run(maps["a"], tmp_path / "missing")
    assert code == 2 and "no such map file or build directory" in err


def test_build_directory_is_read(maps: dict[str, Path], tmp_path: Path) -> None:
    build = tmp_path / "b2"
    build.mkdir()
    (build / "map.aig").write_bytes(maps["a"].read_bytes())
    code, out, _ = run(build, maps["a"])
    assert code == 0 and out.startswith(f"A: {build / 'map.aig'}\n")


def test_png_is_written_and_not_overwritten(maps: dict[str, Path], tmp_path: Path) -> None:
    png = tmp_path / "diff.png"
    code, out, _ = run(maps["a"], maps["higher"], "--png", png)
    assert code == 1 and f"wrote {png}" in out
    first = png.read_bytes()
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = run(maps["a"], maps["higher"], "--png", png)
    assert code == 2 and err == f"Error: {png} exists; use --force to overwrite\n"
    code, _, _ = run(maps["a"], maps["higher"], "--png", png, "--force")
    assert code == 1 and png.read_bytes() == first  # deterministic


def test_exact_catches_a_count_change(maps: dict[str, Path]) -> None:
    assert run(maps["a"], maps["counted"])[0] == 0
    code, out, _ = run(maps["a"], maps["counted"], "--exact")
    assert code == 1
    assert "layer base/count: 1 of 2000 elements differ" in out
    assert "count:       1 cell, largest |B-A| 1 at x=0.075 y=0.125 z=0.025 m (A 3, B 4)" in out


def test_exact_takes_no_tolerance(maps: dict[str, Path]) -> None:
    code, _, err = run(maps["a"], maps["same"], "--exact", "--tol-height", "0.01")
    assert code == 2 and "--exact compares bit for bit" in err


def test_negative_tolerance_is_a_usage_error(maps: dict[str, Path]) -> None:
    code, _, err = run(maps["a"], maps["same"], "--tol-cred", "-1")
    assert code == 2 and "--tol-cred" in err and "must be a finite number >= 0" in err


def test_main_exit_codes(maps: dict[str, Path], tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    from aigtool.cli import main

    for args, want in (([maps["a"], maps["same"]], 0), ([maps["a"], maps["higher"]], 1),
                       ([maps["a"], tmp_path], 2)):
        try:
            code = main(["diff", *map(str, args)]) or 0
        except SystemExit as exc:
            code = exc.code
        assert code == want, args
    assert capsys.readouterr().err == (f"Error: {tmp_path}: no map.aig in this directory "
                                       f"(expected an .aig file or a build directory of "
                                       f"`aigtool build`)\n")


def test_process_exit_code(maps: dict[str, Path]) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "aigtool", "diff", str(maps["a"]),
                           str(maps["higher"])], capture_output=True, text=True, check=False)
    assert proc.returncode == 1, proc.stderr
    assert "DIFFERENT" in proc.stdout


def test_tolerances_come_from_the_config(maps: dict[str, Path], tmp_path: Path) -> None:
    cfg = tmp_path / "ci.toml"
    cfg.write_text("[diff]\ntol_height_m = 0.01\n")
    code, out, _ = run(maps["a"], maps["higher"], "--config", cfg)
    assert code == 0 and "equal (tolerance: height 10.000 mm" in out.splitlines()[2]
    # the command line wins over the file
    code, out, _ = run(maps["a"], maps["higher"], "--config", cfg, "--tol-height", "0.001")
    assert code == 1


def test_bad_config_is_exit_2_one_line(maps: dict[str, Path], tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[diff]\ntol_cred = 3\n")
    code, _, err = run(maps["a"], maps["same"], "--config", cfg)
    assert code == 2
    assert err == f"Error: {cfg}: key 'diff.tol_cred' = 3 is out of range [0.0, 1.0]\n"
