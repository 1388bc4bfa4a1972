"""Small things of issue 10 item 19: -q, --duration 0, a rate over no span, the compile note."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from aigtool.config import load_config
from aigtool.ingest.records import Imu
from aigtool.ingest.writers import write_log

REPO = Path(__file__).resolve().parents[2]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))


def run(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*AIGTOOL, *args], cwd=cwd, env=ENV, capture_output=True, text=True)


def test_build_quiet_prints_nothing_on_success(tmp_path: Path) -> None:
    r = run(tmp_path, "build", str(REPO / "sample_logs" / "parcours" / "parcours.serial"),
            "-o", "o", "-q")
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    assert (tmp_path / "o" / "map.aig").is_file()


def test_simulate_duration_zero_is_a_usage_error(tmp_path: Path) -> None:
    r = run(tmp_path, "simulate", "--duration", "0", "-o", "o")
    assert r.returncode == 2, r.stderr
    assert "--duration" in r.stderr
    assert not (tmp_path / "o").exists()


def test_info_shows_no_rate_over_a_span_below_a_millisecond(tmp_path: Path) -> None:
    recs = [Imu(10**9 + i * 1000, "imu", None, np.zeros(3), np.array([0.0, 0.0, 9.81]))
            for i in range(3)]
    log = write_log(recs, tmp_path / "short.mcap", "mcap", cfg=load_config(None))
    r = run(tmp_path, "info", str(log))
    assert r.returncode == 0, r.stderr
    assert " Hz" not in r.stdout, r.stdout
    imu_rows = [line for line in r.stdout.splitlines() if "Imu" in line]
    assert imu_rows and all(" - " in row for row in imu_rows), r.stdout


def test_the_first_build_says_it_compiles_and_a_warm_one_does_not(tmp_path: Path) -> None:
    env = dict(ENV, NUMBA_CACHE_DIR=str(tmp_path / "numba"))  # a cold cache of its own
    log = str(REPO / "sample_logs" / "parcours" / "parcours.serial")
    first = subprocess.run([*AIGTOOL, "build", log, "-o", "a"], cwd=tmp_path, env=env,
                           capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert "compiling the grid kernels (once)" in first.stderr
    second = subprocess.run([*AIGTOOL, "build", log, "-o", "b"], cwd=tmp_path, env=env,
                            capture_output=True, text=True)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stderr, second.stderr


def test_every_command_help_has_an_example() -> None:
    from click.testing import CliRunner

    from aigtool.cli import cli

    for name in ("build", "info", "live", "metrics", "footholds", "diff", "compare",
                 "simulate", "batch", "config"):
        r = CliRunner().invoke(cli, [name, "--help"])
        assert r.exit_code == 0, r.output
        assert f"aigtool {name} " in r.output, (name, r.output)
    r = CliRunner().invoke(cli, ["build", "--help"])
    for out in ("decisions.csv", "footholds.aig", "pyramid.aig"):
        assert out in r.output


def test_footholds_plot_needs_an_output_and_takes_no_format(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from aigtool.cli import cli

    runner = CliRunner()
    with runner.isolated_filesystem(temp_dir=tmp_path):
        r = runner.invoke(cli, ["footholds", "--build", str(tmp_path), "--plot", "0"])
        assert r.exit_code == 2 and "--plot N needs -o FILE" in r.output, r.output
        r = runner.invoke(cli, ["footholds", "--build", str(tmp_path), "--plot", "0",
                                "--format", "json", "-o", "d.png"])
        assert r.exit_code == 2 and "--format json does not apply" in r.output, r.output
        assert not list(Path.cwd().iterdir())
