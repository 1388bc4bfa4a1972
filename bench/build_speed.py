"""Benchmark: the real-time factor of `aigtool build`, whole process, per log format.

A 10-minute parcours walk is simulated (not shipped: the robot walks the course slowly enough
to keep walking for the whole ten minutes) in all four formats; each log is built by a fresh
`aigtool build` process (imports, reading, mapping, every output file), best of N runs by wall
time. The same is done for the shipped 2-minute sample logs. The peer, measured in the same run,
is rosbags' generic reader (`AnyReader` + `deserialize`) decoding every message of the ROS
logs, the path a tool built on rosbags alone would take, without any mapping.

Usage::

    python bench/build_speed.py [--repeats 3] [--minutes 10] [--walk DIR] [--no-write]

With ``--walk DIR`` the simulated walk is kept in DIR and reused by the next run (it takes about
a minute to simulate). Prints the figures and rewrites the section "## Build speed" of
docs/performance.md. CPU time is user + system time of the build process and its children
(the worker that draws the PNG maps), the figure that does not depend on the machine's load.
"""

from __future__ import annotations

import argparse
import datetime
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import REPO, machine, write_section

SECTION = "## Build speed"
FORMATS = {"mcap": "parcours.mcap", "ros2": "parcours_ros2", "ros1": "parcours.bag",
           "serial": "parcours.serial"}
PARCOURS_M = 6.46  # length of the walked parcours path (docs/simulator.md)


def aigtool(*args: str) -> tuple[float, float]:
    """Run one aigtool process; return its wall time and CPU time (with children) in seconds."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "aigtool", *args], check=True,
                   stdout=subprocess.DEVNULL, cwd=REPO)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def build_time(log: Path, repeats: int, work: Path) -> tuple[float, float]:
    """Return the best wall and best CPU time of `aigtool build log` over `repeats` processes."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        out = work / "out"
        wall, cpu = aigtool("build", str(log), "-o", str(out), "--quiet", "--force")
        best, best_cpu = min(best, wall), min(best_cpu, cpu)
        shutil.rmtree(out, ignore_errors=True)
    return best, best_cpu


def rosbags_time(log: Path) -> tuple[float, int]:
    """Return the wall time of rosbags' AnyReader deserialising every message, and the count."""
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    n = 0
    with AnyReader([log]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return time.perf_counter() - t0, n


def main() -> None:
    """Run the benchmark, print the figures and update docs/performance.md."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--walk", type=Path, default=None,
                    help="keep the simulated walk in this folder and reuse it")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    duration_s = args.minutes * 60
    rows = []
    with tempfile.TemporaryDirectory(prefix="aigtool-bench-") as tmp:
        work = Path(tmp)
        sim = args.walk.resolve() if args.walk is not None else work / "walk"
        speed = PARCOURS_M / duration_s * 0.98
        if not all((sim / name).exists() for name in FORMATS.values()):
            aigtool("simulate", "--terrain", "parcours", "--duration", f"{duration_s:g}",
                    "--walk-speed", f"{speed:.5f}", "--format", "mcap,ros2,ros1,serial",
                    "--no-survey-csv", "-o", str(sim), "--quiet", "--force")
        aigtool("build", str(sim / FORMATS["serial"]), "-o", str(work / "warm"), "--quiet")
        for label, folder, dur in ((f"{args.minutes:g}-minute walk", sim, duration_s),
                                   ("2-minute sample", REPO / "sample_logs" / "parcours",
                                    120.0)):
            for fmt, name in FORMATS.items():
                log = folder / name
                wall, cpu = build_time(log, args.repeats, work)
                peer = ""
                if fmt in ("ros1", "ros2"):
                    t_peer, n = rosbags_time(log)
                    peer = f"{t_peer:.2f} s ({n / t_peer / 1000:.0f}k msg/s)"
                rows.append((label, fmt, dur, wall, cpu, peer))
                print(f"{label:>18} {fmt:>6}: {wall:6.2f} s wall, {dur / wall:6.1f}x real "
                      f"time, {cpu:5.2f} s CPU {peer}", flush=True)
    lines = [SECTION, "",
             "Target: `aigtool build` at least 100x real time for every format on a 10-minute "
             "walk, whole process from start to exit.", "",
             f"Measured {datetime.date.today().isoformat()} on {machine()}, best of "
             f"{args.repeats} runs, by `python bench/build_speed.py`, load average "
             f"{os.getloadavg()[0]:.1f} at the end. CPU time is user + system time of the "
             "build and its worker process, the best of the runs. The peer is rosbags' "
             "`AnyReader` deserialising every message of the same log (no mapping at all).", "",
             "| log | format | log duration | build wall time | real-time factor | CPU time | "
             "peer: rosbags decode only |", "|---|---|---|---|---|---|---|"]
    for label, fmt, dur, wall, cpu, peer in rows:
        lines.append(f"| {label} | {fmt} | {dur:.0f} s | {wall:.2f} s | {dur / wall:.1f}x | "
                     f"{cpu:.2f} s | {peer or 'n/a'} |")
    text = "\n".join(lines) + "\n"
    if not args.no_write:
        print(f"wrote {write_section(SECTION, text)}")


if __name__ == "__main__":
    main()
