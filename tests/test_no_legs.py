"""A log without legs (a laser on a moving or still base): labels from the data, no empty tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cli_capture import run_cli

from aigtool.config import Config
from aigtool.ingest.records import LaserScan, Record, Transform
from aigtool.ingest.writers import write_log
from aigtool.report.decisions import NO_LEGS


def laser_records(moving: bool, duration_s: float = 3.0) -> list[Record]:
    """Return TF odom -> base_link at 50 Hz and a laser pitched 30 degrees down, 25 Hz."""
    t0 = 1_000_000_000
    pitch = math.radians(30.0)
    out: list[Record] = [Transform(t0, "base_link", "scan_link", np.array([0.0, 0.0, 0.5]),
                                   np.array([0.0, math.sin(pitch / 2), 0.0,
                                             math.cos(pitch / 2)]), True)]
    for i in range(int(duration_s * 50)):
        t = t0 + i * 20_000_000
        x = 0.002 * i if moving else 0.0
        out.append(Transform(t, "odom", "base_link", np.array([x, 0.0, 0.0]),
                             np.array([0.0, 0.0, 0.0, 1.0])))
        if i % 2 == 0:
            out.append(LaserScan(t + 1, "scan_link", -math.pi / 4, (math.pi / 2) / 180, 0.05,
                                 5.0, np.full(181, 1.0)))
    return out


run = run_cli


@pytest.fixture(scope="module")
def builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    work = tmp_path_factory.mktemp("nolegs")
    out = {}
    for name, moving in (("moving", True), ("still", False)):
        log = write_log(laser_records(moving), work / f"{name}.mcap", "mcap", cfg=Config())
        code, text, err = run("build", str(log), "-o", str(work / name))
        assert code == 0, err
        assert text.count(NO_LEGS) == 1, text  # said once, in the build's table
        out[name] = work / name
    return out


def test_footholds_says_there_are_no_legs_instead_of_an_empty_table(
        builds: dict[str, Path]) -> None:
    code, out, err = run("footholds", "--build", str(builds["moving"]))
    assert code == 0 and out == NO_LEGS + "\n", (out, err)
    code, out, err = run("footholds", "--build", str(builds["moving"]), "--plot", "0", "-o",
                         str(builds["moving"] / "x.png"))
    assert code == 1 and NO_LEGS in err and not (builds["moving"] / "x.png").exists()


def test_metrics_says_so_and_takes_the_builds_own_path(builds: dict[str, Path],
                                                      tmp_path: Path) -> None:
    survey = tmp_path / "flat.csv"
    xs, ys = np.meshgrid(np.arange(-1.0, 3.0, 0.02), np.arange(-1.5, 1.5, 0.02))
    survey.write_text("x,y,z\n" + "".join(f"{x:.2f},{y:.2f},0.05\n"
                                          for x, y in zip(xs.ravel(), ys.ravel(), strict=True)))
    code, out, err = run("metrics", "--survey", str(survey), "--build", str(builds["moving"]))
    assert code == 0, err
    assert out.count(NO_LEGS) == 1 and "footholds     " not in out
    assert "the build's own path (path.csv)" in out
    code, out, err = run("metrics", "--survey", str(survey), "--build", str(builds["still"]),
                         "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["coverage"] is None
    assert any("never moved" in n for n in report["notes"])


def test_path_csv_and_the_pictures_follow_the_data(builds: dict[str, Path]) -> None:
    lines = (builds["moving"] / "path.csv").read_text().splitlines()
    assert lines[0] == "t_ns,x,y,z" and len(lines) == 151
    assert lines[-1].startswith("3980000000,0.298000,")
    still = (builds["still"] / "path.csv").read_text().splitlines()
    assert {line.split(",", 1)[1] for line in still[1:]} == {"0.000000,0.000000,0.000000"}
    header = (builds["moving"] / "elevation.ply").read_bytes().split(b"end_header")[0]
    assert b"world frame odom" in header and b"property uchar classified" in header
