"""Benchmark `aigtool live` against the virtual robot over a real pseudo-terminal.

Runs ``aigtool simulate --serial`` (the robot) and ``aigtool live`` (the host) as two processes,
as a user would, both writing CLOCK_MONOTONIC timing logs (``--timing``): the robot stamps
every frame right after writing it to the pty, the host stamps every frame when the map holds
it and every decision when its JSON line is out. Both clocks are the same kernel clock, so the
differences are the latencies. Then the capture is rebuilt with ``aigtool build`` and compared
with the session's final map by ``aigtool diff --exact``.

    python bench/live_latency.py                       # 1x and 10x, 60 s of walk each
    python bench/live_latency.py --speeds 10 --duration 120 --write-docs
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, machine, write_section  # noqa: E402

AIGTOOL = [sys.executable, "-m", "aigtool"]


def _wait_for(pred, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise SystemExit(f"bench: timed out waiting for {what}")
        time.sleep(0.05)


def run_once(work: Path, speed: float, duration_s: float, snapshot_every_s: float) -> dict:
    """Return the figures of one robot + live session at `speed` x real time."""
    work.mkdir(parents=True, exist_ok=True)
    robot_log = work / "robot.err"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    robot = subprocess.Popen(
        [*AIGTOOL, "simulate", "--serial", "--terrain", "parcours", "--duration",
         f"{duration_s:g}", "--speed", f"{speed:g}", "--timing", str(work / "robot.csv")],
        stdout=subprocess.PIPE, stderr=robot_log.open("w"), text=True, env=env, cwd=work)
    assert robot.stdout is not None
    port = robot.stdout.readline().strip()
    live = subprocess.Popen(
        [*AIGTOOL, "live", "--port", port, "-o", str(work / "out"), "--timing",
         str(work / "live.csv"), "--snapshot-every", f"{snapshot_every_s:g}", "--quiet"],
        stdout=(work / "decisions.jsonl").open("w"), stderr=(work / "live.err").open("w"),
        env=env, cwd=work)
    t0 = time.monotonic()
    _wait_for(lambda: "walk finished" in robot_log.read_text(), duration_s / speed + 60,
              "the end of the walk")
    wall = time.monotonic() - t0
    time.sleep(1.0)
    live.send_signal(signal.SIGINT)
    rc = live.wait(timeout=120)
    robot.send_signal(signal.SIGINT)
    robot.wait(timeout=30)
    if rc != 0:
        raise SystemExit(f"bench: aigtool live exited {rc}: {(work / 'live.err').read_text()}")

    import pandas as pd

    sent = pd.read_csv(work / "robot.csv")
    got = pd.read_csv(work / "live.csv")
    frames = got[got.kind == "frame"].merge(sent, on=["t_ns", "type"], how="inner")
    at_end = got[got.kind == "frame_at_end"].merge(sent, on=["t_ns", "type"], how="inner")
    decisions = got[got.kind == "decision"].merge(sent, on=["t_ns", "type"], how="inner")
    map_ms = (frames.done_mono_ns - frames.mono_ns).to_numpy() * 1e-6
    dec_ms = (decisions.done_mono_ns - decisions.mono_ns).to_numpy() * 1e-6

    rebuilt = work / "rebuilt"
    subprocess.run([*AIGTOOL, "build", str(work / "out" / "capture.serial"), "-o", str(rebuilt),
                    "--quiet", "--force"], check=True, env=env, cwd=work,
                   stdout=subprocess.DEVNULL)
    diff = subprocess.run([*AIGTOOL, "diff", "--exact", str(work / "out" / "map.aig"),
                           str(rebuilt / "map.aig")], env=env, cwd=work,
                          capture_output=True, text=True)
    return {
        "speed": speed, "duration_s": duration_s, "wall_s": wall,
        "snapshot_every_s": snapshot_every_s,
        "frames_sent": len(sent), "frames_mapped": len(frames) + len(at_end),
        "frames_lost": len(sent) - len(frames) - len(at_end),
        "transport_p50": float(np.percentile(
            (decisions.recv_mono_ns - decisions.mono_ns) * 1e-6, 50)),
        "queue_p50": float(np.percentile(
            (decisions.picked_mono_ns - decisions.recv_mono_ns) * 1e-6, 50)),
        "hold_p50": float(np.percentile(
            (decisions.start_mono_ns - decisions.picked_mono_ns) * 1e-6, 50)),
        "decide_p50": float(np.percentile(
            (decisions.done_mono_ns - decisions.start_mono_ns) * 1e-6, 50)),
        # the pipeline and decision part, wall clock and the host thread's CPU, p99
        "decide_wall_p99": float(np.percentile(
            (decisions.done_mono_ns - decisions.start_mono_ns) * 1e-6, 99)),
        "decide_cpu_p99": float(np.percentile(
            (decisions.done_cpu_ns - decisions.start_cpu_ns) * 1e-6, 99)),
        "map_p50": float(np.percentile(map_ms, 50)), "map_p99": float(np.percentile(map_ms, 99)),
        "map_max": float(map_ms.max()),
        "decisions": len(dec_ms),
        "dec_p50": float(np.percentile(dec_ms, 50)), "dec_p99": float(np.percentile(dec_ms, 99)),
        "dec_max": float(dec_ms.max()),
        "rebuild_identical": diff.returncode == 0,
        "worst (robot ms, total, parts, CPU of the last part; ms)": _worst(decisions),
    }


def _worst(decisions):  # type: ignore[no-untyped-def]
    """Return the parts of the slowest decisions (ms): where the tail's time was spent.

    Each: robot time since the first decision, the latency, and its parts: robot to reader
    (the pty and the host's loop finishing its turn), queue, order hold, and the pipeline with
    the footholds stage; last, the host thread's CPU time in that last part (the rest of it
    the thread did not run: the scheduler's).
    """
    d = decisions.assign(total=decisions.done_mono_ns - decisions.mono_ns)
    d = d.sort_values("total", ascending=False).head(4)
    t0 = int(decisions.t_ns.min())
    return [tuple(round(float(x) * 1e-6, 2) for x in (
        r.t_ns - t0, r.total, r.recv_mono_ns - r.mono_ns, r.picked_mono_ns - r.recv_mono_ns,
        r.start_mono_ns - r.picked_mono_ns, r.done_mono_ns - r.start_mono_ns,
        r.done_cpu_ns - r.start_cpu_ns))
        for r in d.itertuples()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speeds", default="1,10", help="comma list of time factors")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of walk per run")
    ap.add_argument("--snapshot-every", type=float, default=10.0,
                    help="live --snapshot-every (wall seconds)")
    ap.add_argument("--repeats", type=int, default=1, help="sessions per rate")
    ap.add_argument("--write-docs", action="store_true",
                    help="write the table into docs/performance.md")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="aigtool-live-bench-") as tmp:
        for speed in (float(s) for s in args.speeds.split(",")):
            for k in range(args.repeats):
                r = run_once(Path(tmp) / f"x{speed:g}-{k}", speed, args.duration,
                             args.snapshot_every)
                rows.append(r)
                print(r, flush=True)
    table = ["| rate | walk | frames sent | lost | map latency p50 / p99 / max | "
             "decisions | decision latency p50 / p99 / max | of which (p50): robot to "
             "reader / queue / order hold / pipeline and decision | rebuilt map |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        table.append(
            f"| {r['speed']:g}x | {r['duration_s']:g} s | {r['frames_sent']} | "
            f"{r['frames_lost']} | {r['map_p50']:.2f} / {r['map_p99']:.2f} / "
            f"{r['map_max']:.1f} ms | {r['decisions']} | {r['dec_p50']:.2f} / "
            f"{r['dec_p99']:.2f} / {r['dec_max']:.1f} ms | {r['transport_p50']:.2f} / "
            f"{r['queue_p50']:.2f} / {r['hold_p50']:.2f} / {r['decide_p50']:.2f} ms | "
            f"{'identical' if r['rebuild_identical'] else 'DIFFERENT'} |")
    text = "\n".join(table)
    print(text)
    if args.write_docs:
        date = time.strftime("%Y-%m-%d")
        body = (f"Measured {date} with `python bench/live_latency.py --speeds {args.speeds} "
                f"--duration {args.duration:g} --snapshot-every {args.snapshot_every:g} "
                f"--repeats {args.repeats}` on "
                f"{machine()}.\n\n" + text + "\n")
        write_section("## Live: latency over the pty (measured)", body)


if __name__ == "__main__":
    main()
