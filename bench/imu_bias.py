"""Benchmark: the map's height bias under IMU biases beyond the rest calibration's limit.

For each terrain and each scale of the simulator's IMU biases (``sim.gyro_bias_rps`` and
``sim.accel_bias_mps2`` times 1, 2, 4, 8; the same seed, so the same bias directions scaled)
the simulator writes a log (default realism: calibration error, latency, 4 N force noise),
``aigtool build`` maps it and ``aigtool metrics --truth`` measures the map against the survey:
the mean signed height error (``elevation_bias_m``), the share of false obstacles (cells more
than 3 cm above the survey) and the body height's error at the end of the path.

Usage::

    python bench/imu_bias.py [--terrains flat,parcours] [--scales 1,2,4,8] [--duration S]
                             [--code DIR] [--ideal-robot]

``--code DIR`` runs another checkout's aigtool (a before/after comparison: the logs come from
the simulator of that checkout too). Each run takes about 15 s (simulate, build, metrics) on a
quiet machine. Prints one line per run and, as its last line,
``imu-bias: worst |map bias| X cm, worst false obstacles Y % (scales ...)``. docs/robot.md
("IMU biases beyond the rest calibration") gives the figures. Tests never depend on them.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from common import REPO, machine

GYRO_BIAS_RPS, ACCEL_BIAS_MPS2 = 0.005, 0.05
"""The simulator's default bias sigmas (config sim.*), the scale 1."""


def aigtool(code: Path, *args: str) -> str:
    """Return the stdout of ``python -m aigtool ARGS`` run from the checkout `code`."""
    env = dict(os.environ, PYTHONPATH=str(code))
    done = subprocess.run([sys.executable, "-m", "aigtool", *args], env=env, cwd=code,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"aigtool {' '.join(args)} failed:\n{done.stderr}")
    return done.stdout


def end_height_error_m(build: Path, truth: Path) -> float:
    """Return the body height's error at the path's end: build's path.csv minus truth's body.

    Both start at the ground under the lowest standing foot (flat: z = 0 in both frames).
    """
    with open(build / "path.csv", newline="") as f:
        path = list(csv.DictReader(f))
    with open(truth, newline="") as f:
        body = [r for r in csv.DictReader(f) if r["kind"] == "body"]
    t_end = int(path[-1]["t_ns"])
    last = min(body, key=lambda r: abs(int(r["t_ns"]) - t_end))
    return float(path[-1]["z"]) - float(last["z"])


def one_run(code: Path, work: Path, terrain: str, scale: float, duration: float | None,
            ideal: bool) -> dict[str, float]:
    """Return the map bias, false-obstacle share and end height error of one simulated log."""
    run = work / f"{terrain}-x{scale:g}"
    cfg = run / "bias.toml"
    run.mkdir(parents=True)
    cfg.write_text(f"[sim]\ngyro_bias_rps = {GYRO_BIAS_RPS * scale!r}\n"
                   f"accel_bias_mps2 = {ACCEL_BIAS_MPS2 * scale!r}\n")
    sim = run / "sim"
    extra = (["--duration", str(duration)] if duration else []) + (
        ["--ideal-robot"] if ideal else [])
    aigtool(code, "simulate", "--terrain", terrain, "--config", str(cfg), "-q", "-o", str(sim),
            *extra)
    build = run / "build"
    aigtool(code, "build", str(sim / f"{terrain}.mcap"), "-q", "-o", str(build))
    report = json.loads(aigtool(code, "metrics", "--survey", str(sim / "survey.ply"), "--build",
                                str(build), "--truth", str(sim / "truth.csv"), "--json"))
    return {"bias_m": report["elevation_bias_m"], "false": report["false_obstacle_rate"],
            "mae_m": report["elevation_mae_m"],
            "z_end_m": end_height_error_m(build, sim / "truth.csv")}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; return the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--terrains", default="flat,parcours")
    ap.add_argument("--scales", default="1,2,4,8")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--code", type=Path, default=REPO)
    ap.add_argument("--ideal-robot", action="store_true")
    args = ap.parse_args(argv)
    scales = [float(s) for s in args.scales.split(",")]
    print(f"# {machine()}; load {os.getloadavg()[0]:.2f}; code {args.code}")
    worst_bias, worst_false = 0.0, 0.0
    with tempfile.TemporaryDirectory(prefix="aigtool-imu-bias-") as tmp:
        for terrain in args.terrains.split(","):
            for scale in scales:
                r = one_run(args.code.resolve(), Path(tmp), terrain, scale, args.duration,
                            args.ideal_robot)
                worst_bias = max(worst_bias, abs(r["bias_m"]))
                worst_false = max(worst_false, r["false"])
                print(f"{terrain:9s} x{scale:<3g} map bias {100 * r['bias_m']:+6.2f} cm, MAE "
                      f"{100 * r['mae_m']:5.2f} cm, false obstacles {100 * r['false']:5.1f} %, "
                      f"body height at the end {100 * r['z_end_m']:+6.2f} cm "
                      f"(load {os.getloadavg()[0]:.2f})", flush=True)
    print(f"imu-bias: worst |map bias| {100 * worst_bias:.2f} cm, worst false obstacles "
          f"{100 * worst_false:.1f} % (scales {args.scales})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
