"""`aigtool metrics` end to end on a short simulated parcours."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from aigtool.build import run_build
from aigtool.config import Config
from aigtool.rules import load_rules
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate

KEYS = ("elevation_mae_m", "elevation_rmse_m", "elevation_p95_m", "coverage",
        "unclassified_fraction", "false_obstacle_rate", "footholds")


@pytest.fixture(scope="module")
def sim_build(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    cfg = Config()
    out = tmp_path_factory.mktemp("sim")
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=20.0), cfg)
    write_outputs(sim, out, ("mcap",), cfg=cfg)
    build = tmp_path_factory.mktemp("b") / "build"
    run_build(out / "parcours.mcap", build, cfg, load_rules(None), force=False)
    return out, build


def run(*args: str) -> tuple[int, str, str]:
    from aigtool.cli import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def test_json_has_the_promised_keys(sim_build: tuple[Path, Path]) -> None:
    sim, build = sim_build
    code, out, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build", str(build),
                         "--truth", str(sim / "truth.csv"), "--json")
    assert code == 0, err
    report = json.loads(out)
    for key in KEYS:
        assert key in report
    f = report["footholds"]
    for key in ("expected", "collision", "early", "count"):
        assert key in f
    # the first metres of the parcours are flat floor: the map matches the survey there
    assert report["cells"]["compared"] > 50
    assert 0.0 <= report["elevation_mae_m"] < 0.03
    assert 0.0 < report["coverage"] <= 1.0
    assert "odom frame" in report["parameters"]["frame"]
    if (build / "decisions.csv").exists():
        assert f["count"] > 0
        assert f["expected"] + f["collision"] + f["early"] == pytest.approx(1.0)


def test_table_png_and_no_overwrite(sim_build: tuple[Path, Path], tmp_path: Path) -> None:
    sim, build = sim_build
    png = tmp_path / "m.png"
    args = ("metrics", "--survey", str(sim / "survey.csv"), "--build", str(build), "--png",
            str(png))
    code, out, err = run(*args)
    assert code == 0, err
    assert "elevation     MAE" in out and f"wrote {png}" in out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and b"tIME" not in data
    code, _, err = run(*args)
    assert code == 1 and err.strip() == f"Error: {png} exists; use --force to overwrite"
    code, _, err = run(*args, "--force")
    assert code == 0 and png.read_bytes() == data  # deterministic bytes


def test_bad_inputs_are_one_line_errors(sim_build: tuple[Path, Path], tmp_path: Path) -> None:
    sim, build = sim_build
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    code, _, err = run("metrics", "--survey", str(bad), "--build", str(build))
    assert code == 1 and err.startswith(f"Error: {bad}: expected columns x, y, z")
    assert err.count("\n") == 1
    code, _, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build",
                       str(tmp_path / "nobuild"))
    assert code == 1 and "no such build directory" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build", str(empty))
    assert code == 1 and "map.aig: no such map file" in err


def test_a_survey_that_does_not_overlap_the_map_is_an_error_naming_both(
        sim_build: tuple[Path, Path], tmp_path: Path) -> None:
    _, build = sim_build
    far = tmp_path / "far.csv"
    far.write_text("x,y,z\n" + "".join(f"{100 + i * 0.02},{100 + j * 0.02},0.0\n"
                                       for i in range(20) for j in range(20)))
    code, out, err = run("metrics", "--survey", str(far), "--build", str(build),
                         "--no-align")
    assert code == 1 and out == "", out
    assert err.count("\n") == 1 and str(far) in err and "does not overlap" in err, err
    assert "x 100.00..100.38 m" in err and "the map's classified cells (x " in err, err
