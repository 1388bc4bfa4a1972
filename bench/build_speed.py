"""Benchmark: the real-time factor of `aigtool build`, whole process, per log format and length.

A 10-minute parcours walk is simulated (not shipped: the robot walks the course slowly enough
to keep walking for the whole ten minutes) in all four formats; each log is built by a fresh
`aigtool build` process (imports, reading, mapping, every output file), best of N runs by wall
time. The same is done for the shipped 2-minute sample logs. The peer, measured in the same run,
is rosbags' generic reader (`AnyReader` + `deserialize`) decoding every message of the ROS
logs, the path a tool built on rosbags alone would take, without any mapping.

The length-scaling curve builds MCAP walks of 1, 2, 5, 10 and 30 minutes (simulated the same
way: the course walked once, slower for a longer log) and a 10-second walk whose build time
stands for the fixed start-up (imports, numba's first call, the exports of a map of the same
window). The scaling check is ``T(10 min) - S <= 5.2 x (T(2 min) - S)`` with S that fixed cost.

Usage::

    python bench/build_speed.py [--repeats 3] [--minutes 10] [--walk DIR] [--no-write]
                                [--formats mcap,ros2,ros1,serial] [--curve 1,2,5,10,30]
                                [--against OTHER_CHECKOUT]

``--formats ''`` or ``--curve ''`` leaves that part out. ``--against DIR`` builds each log of
the per-format part with another checkout's package too (main's tree from ``git archive``),
just before this one's, and prints its figures beside. With ``--walk DIR`` the simulated walks
are kept in DIR and reused by the next run (simulating takes about a minute per 10 minutes of
log). Prints the figures and rewrites the section "## Build speed" of docs/performance.md.
CPU time is user + system time of the build process and its children (the worker that draws
the PNG maps), the figure that does not depend on the machine's load. Before timing, the
package is byte-compiled (``compileall``) as an installed package is, so that no build
compiles aigtool's modules from source (this machine sets PYTHONDONTWRITEBYTECODE=1).
"""

from __future__ import annotations

import argparse
import compileall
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
MAX_SPEED_MPS = 0.3  # robot.max_speed_mps: a 10-second walk covers part of the course
STARTUP_S = 10.0  # the length of the walk whose build stands for the fixed start-up


def aigtool(*args: str, tree: Path = REPO) -> tuple[float, float]:
    """Run one aigtool process; return its wall time and CPU time (with children) in seconds.

    `tree` is the checkout whose package runs (this one, or ``--against``'s).
    """
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(tree)}
    subprocess.run([sys.executable, "-m", "aigtool", *args], check=True,
                   stdout=subprocess.DEVNULL, cwd=tree, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def build_time(log: Path, repeats: int, work: Path, tree: Path = REPO) -> tuple[float, float]:
    """Return the best wall and best CPU time of `aigtool build log` over `repeats` processes."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        out = work / "out"
        wall, cpu = aigtool("build", str(log.resolve()), "-o", str(out), "--quiet", "--force",
                            tree=tree)
        best, best_cpu = min(best, wall), min(best_cpu, cpu)
        shutil.rmtree(out, ignore_errors=True)
    return best, best_cpu


def simulated(folder: Path, duration_s: float, formats: str) -> Path:
    """Return `folder` holding a parcours walk of `duration_s` in `formats` (simulated once)."""
    names = [FORMATS[f] for f in formats.split(",")]
    if not all((folder / name).exists() for name in names):
        speed = min(PARCOURS_M / duration_s * 0.98, MAX_SPEED_MPS)
        aigtool("simulate", "--terrain", "parcours", "--duration", f"{duration_s:g}",
                "--walk-speed", f"{speed:.5f}", "--format", formats, "--no-survey-csv",
                "-o", str(folder), "--quiet", "--force")
    return folder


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


def format_rows(args: argparse.Namespace, work: Path, walks: Path) -> list[str]:
    """Return the table rows of the per-format part (the walk and the shipped sample)."""
    formats = [f for f in args.formats.split(",") if f]
    duration_s = args.minutes * 60
    sim = simulated(walks / f"walk{args.minutes:g}", duration_s, ",".join(FORMATS))
    rows = []
    for label, folder, dur in ((f"{args.minutes:g}-minute walk", sim, duration_s),
                               ("2-minute sample", REPO / "sample_logs" / "parcours", 120.0)):
        for fmt in formats:
            log = folder / FORMATS[fmt]
            if args.against is not None:  # the other checkout first, in the same minute
                a_wall, a_cpu = build_time(log, args.repeats, work, args.against)
                print(f"{label:>18} {fmt:>6}: against {args.against}: {a_wall:6.2f} s wall, "
                      f"{dur / a_wall:6.1f}x real time, {a_cpu:5.2f} s CPU "
                      f"(load {os.getloadavg()[0]:.1f})", flush=True)
            wall, cpu = build_time(log, args.repeats, work)
            peer = ""
            if fmt in ("ros1", "ros2"):
                t_peer, n = rosbags_time(log)
                peer = f"{t_peer:.2f} s ({n / t_peer / 1000:.0f}k msg/s)"
            load = os.getloadavg()[0]
            print(f"{label:>18} {fmt:>6}: {wall:6.2f} s wall, {dur / wall:6.1f}x real "
                  f"time, {cpu:5.2f} s CPU {peer} (load {load:.1f})", flush=True)
            rows.append(f"| {label} | {fmt} | {dur:.0f} s | {wall:.2f} s | {dur / wall:.1f}x | "
                        f"{cpu:.2f} s | {peer or 'n/a'} | {load:.1f} |")
    return rows


def curve_rows(args: argparse.Namespace, work: Path, walks: Path) -> list[str]:
    """Return the lines of the length-scaling part: the curve and the scaling check."""
    minutes = [float(m) for m in args.curve.split(",") if m]
    points: dict[float, tuple[float, float]] = {}
    for dur in [STARTUP_S, *(m * 60 for m in minutes)]:
        folder = simulated(walks / f"mcap{dur:g}s", dur, "mcap")
        points[dur] = build_time(folder / FORMATS["mcap"], args.repeats, work)
        wall, cpu = points[dur]
        print(f"curve {dur:7.0f} s: {wall:6.2f} s wall, {dur / wall:6.1f}x, {cpu:5.2f} s CPU "
              f"(load {os.getloadavg()[0]:.1f})", flush=True)
    s_wall, s_cpu = points[STARTUP_S]
    lines = ["| log length | build wall time | real-time factor | CPU time | wall minus start-up "
             "| per minute of log (wall, CPU, both minus start-up) |", "|---|---|---|---|---|---|"]
    for dur, (wall, cpu) in points.items():
        per = ("-" if dur == STARTUP_S else
               f"{(wall - s_wall) / (dur / 60):.3f} s, {(cpu - s_cpu) / (dur / 60):.3f} s")
        lines.append(f"| {dur:g} s | {wall:.2f} s | {dur / wall:.1f}x | {cpu:.2f} s | "
                     f"{wall - s_wall:.2f} s | {per} |")
    if 120.0 in points and 600.0 in points:
        for what, k in (("wall", 0), ("CPU", 1)):
            t2, t10, s0 = points[120.0][k], points[600.0][k], points[STARTUP_S][k]
            ratio = (t10 - s0) / (t2 - s0) if t2 > s0 else float("inf")
            verdict = "met" if ratio <= 5.2 else "NOT met"
            lines += ["", f"Scaling ({what}): (T(10 min) - S) / (T(2 min) - S) = "
                      f"({t10:.2f} - {s0:.2f}) / ({t2:.2f} - {s0:.2f}) = {ratio:.2f} "
                      f"(target <= 5.2: {verdict})."]
    return lines


def main() -> None:
    """Run the benchmark, print the figures and update docs/performance.md."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--walk", type=Path, default=None,
                    help="keep the simulated walks in this folder and reuse them")
    ap.add_argument("--formats", default=",".join(FORMATS),
                    help="formats of the per-format part ('' leaves it out)")
    ap.add_argument("--curve", default="1,2,5,10,30",
                    help="minutes of the length-scaling curve, MCAP ('' leaves it out)")
    ap.add_argument("--against", type=Path, default=None,
                    help="another checkout (e.g. main's, from git archive) built before each "
                         "figure of the per-format part, for an A/B on the same machine")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    compileall.compile_dir(str(REPO / "aigtool"), quiet=1)
    if args.against is not None:
        args.against = args.against.resolve()
        compileall.compile_dir(str(args.against / "aigtool"), quiet=1)
    with tempfile.TemporaryDirectory(prefix="aigtool-bench-") as tmp:
        work = Path(tmp)
        walks = args.walk.resolve() if args.walk is not None else work / "walks"
        warm = simulated(walks / f"mcap{STARTUP_S:g}s", STARTUP_S, "mcap") / FORMATS["mcap"]
        aigtool("build", str(warm), "-o", str(work / "warm"), "--quiet")  # numba's cache
        if args.against is not None:
            aigtool("build", str(warm), "-o", str(work / "warm"), "--quiet", "--force",
                    tree=args.against)
        rows = format_rows(args, work, walks) if args.formats else []
        curve = curve_rows(args, work, walks) if args.curve else []
    lines = [SECTION, "",
             "Targets: `aigtool build` at least 200x real time for every format on a 10-minute "
             "walk, 80x on the 2-minute sample, whole process from start to exit; the 10-minute "
             "build at most 5.2x the 2-minute one, the fixed start-up taken off both.", "",
             f"Measured {datetime.date.today().isoformat()} on {machine()}, best of "
             f"{args.repeats} runs, by `python bench/build_speed.py`, load average "
             f"{os.getloadavg()[0]:.1f} at the end. CPU time is user + system time of the "
             "build and its worker process, the best of the runs. The peer is rosbags' "
             "`AnyReader` deserialising every message of the same log (no mapping at all).", ""]
    if rows:
        lines += ["| log | format | log duration | build wall time | real-time factor | CPU time | "
                  "peer: rosbags decode only | load |", "|---|---|---|---|---|---|---|---|",
                  *rows, ""]
    if curve:
        lines += [f"Length scaling (MCAP; S = the build of a {STARTUP_S:g}-second walk):", "",
                  *curve, ""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        print(f"wrote {write_section(SECTION, text)}")


if __name__ == "__main__":
    main()
