"""`aigtool metrics` end to end on a short simulated parcours."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_capture import run_cli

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


run = run_cli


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
    assert "map's frame odom by its first pose" in report["parameters"]["frame"]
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


def _body_rows(truth_csv: Path) -> list[dict[str, str]]:
    import csv

    with truth_csv.open() as fh:
        return [r for r in csv.DictReader(fh) if r["kind"] == "body"]


def test_truth_as_tum_and_as_plain_csv_gives_the_simulators_figures(
        sim_build: tuple[Path, Path], tmp_path: Path) -> None:
    import math

    sim, build = sim_build
    rows = _body_rows(sim / "truth.csv")
    tum = tmp_path / "gt.tum"
    tum.write_text("# t x y z qx qy qz qw\n" + "".join(
        f"{int(r['t_ns']) / 1e9:.9f} {r['x']} {r['y']} {r['z']} 0 0 "
        f"{math.sin(float(r['yaw']) / 2):.12f} {math.cos(float(r['yaw']) / 2):.12f}\n"
        for r in rows))
    plain = tmp_path / "gt.csv"
    plain.write_text("t_ns,x,y,z,yaw\n" + "".join(
        f"{r['t_ns']},{r['x']},{r['y']},{r['z']},{r['yaw']}\n" for r in rows))
    reports = {}
    for name, path in (("sim", sim / "truth.csv"), ("tum", tum), ("csv", plain)):
        code, out, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build",
                             str(build), "--truth", str(path), "--json")
        assert code == 0, err
        reports[name] = json.loads(out)
    for name in ("tum", "csv"):
        r = reports[name]
        assert r["parameters"]["alignment"]["mode"] == "first"
        assert f"({name}, {len(rows)} poses)" in r["parameters"]["path"]
        # the same path and the same start: the same coverage; the heights within a millimetre
        # (the simulator's start takes the ground from the feet, a plain file from the body)
        assert r["coverage"] == reports["sim"]["coverage"]
        assert abs(r["elevation_mae_m"] - reports["sim"]["elevation_mae_m"]) < 1e-3
        assert "the truth lists no foot touch-downs" in " ".join(r["notes"])


def test_fit_recovers_a_known_rigid_offset_of_the_truth(sim_build: tuple[Path, Path],
                                                         tmp_path: Path) -> None:
    import math

    import numpy as np

    sim, build = sim_build
    lines = (build / "path.csv").read_text().splitlines()
    assert lines[0] == "t_ns,x,y,z" and len(lines) > 100
    path = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    # The truth in a frame 40 degrees turned and shifted: map = R truth + t
    yaw, t = math.radians(40.0), np.array([1.5, -0.75, 0.2])
    rot = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                    [0, 0, 1]])
    truth = (path[:, 1:] - t) @ rot
    tum = tmp_path / "gt.tum"
    tum.write_text("".join(f"{int(ts)}e-9 {x:.7f} {y:.7f} {z:.7f} 0 0 0 1\n"
                           for ts, (x, y, z) in zip(path[:, 0], truth, strict=True)))
    # The survey goes into the truth's frame with it (the inverse, as a 4x4 matrix file); the
    # fit then brings both back.
    inverse = np.eye(4)
    inverse[:3, :3], inverse[:3, 3] = rot.T, -rot.T @ t
    matrix = tmp_path / "survey-to-truth.txt"
    matrix.write_text("\n".join(" ".join(f"{v:.12f}" for v in row) for row in inverse) + "\n")
    code, out, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build", str(build),
                         "--truth", str(tum), "--align", "fit", "--json",
                         "--survey-transform", str(matrix))
    assert code == 0, err
    a = json.loads(out)["parameters"]["alignment"]
    assert a["mode"] == "fit" and a["poses"] == len(path)
    assert math.degrees(a["yaw_rad"]) == pytest.approx(40.0, abs=1e-4)
    assert a["translation_m"] == pytest.approx(t.tolist(), abs=1e-5)
    assert a["residual_rms_m"] < 1e-5


def test_a_truth_file_with_a_missing_column_is_one_line(sim_build: tuple[Path, Path],
                                                        tmp_path: Path) -> None:
    sim, build = sim_build
    bad = tmp_path / "gt.csv"
    bad.write_text("t,x,y\n1.0,0,0\n")
    code, out, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build", str(build),
                         "--truth", str(bad))
    assert code == 1 and out == ""
    assert err == (f"Error: {bad}: no column z (a truth trajectory needs t_ns or t, x, y, z); "
                   f"found t, x, y\n")


def test_without_truth_coverage_follows_the_builds_own_path(sim_build: tuple[Path, Path]
                                                            ) -> None:
    sim, build = sim_build
    code, out, err = run("metrics", "--survey", str(sim / "survey.ply"), "--build", str(build),
                         "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["parameters"]["path"] == "the build's own path (path.csv)"
    assert report["coverage"] is not None and report["cells"]["corridor"] > 0
