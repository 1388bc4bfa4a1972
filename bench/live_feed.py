"""Profile `aigtool live`'s pipeline feeds in one process, frame by frame, without a pty.

The simulated walk's serial bytes go through the live session's own decoder and order rule
in small pieces (as a serial driver hands them over), and every batch of records that the
order rule releases is fed to the pipeline with the footholds stage attached, exactly as
:class:`aigtool.live.session.LiveSession` does. Each feed is timed twice, wall
(``perf_counter``) and CPU of this thread (``thread_time``): the CPU time is the figure that
carries over from a loaded machine to a quiet one. The lift-off feeds (the ones that make
decisions) are reported apart, with the time to each leg's decision from the feed's start.

    python bench/live_feed.py                       # 30 s of the parcours walk
    python bench/live_feed.py --profile 25          # and cProfile's top 25 of the lift-off feeds
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aigtool.config import Config  # noqa: E402
from aigtool.footholds import DecisionRecorder  # noqa: E402
from aigtool.ingest.order import CLOCK_RESTART_NS, RecordOrder  # noqa: E402
from aigtool.ingest.serial import StreamDecoder, decode_bytes  # noqa: E402
from aigtool.live.session import SERIAL_REORDER_WINDOW_NS, warm_up  # noqa: E402
from aigtool.pipeline import Pipeline  # noqa: E402
from aigtool.rules import load_rules  # noqa: E402
from aigtool.sim.simulate import settings_from_config, simulate  # noqa: E402


def chunks_of(data: bytes, piece: int) -> list[bytes]:
    """Return `data` cut into pieces of `piece` bytes (the last one shorter)."""
    return [data[i:i + piece] for i in range(0, len(data), piece)]


def run(duration_s: float, piece: int, profile: int) -> dict[str, object]:
    """Return the per-feed timings of one walk fed as the live session feeds it."""
    cfg = Config()
    rules = load_rules(None)
    warm_up(rules)
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=duration_s), cfg)
    data = sim.serial_bytes
    recorder = DecisionRecorder(cfg.footholds)
    dec_stamps: list[int] = []

    def on_liftoff(pipe: Pipeline, event: object) -> None:
        recorder(pipe, event)
        dec_stamps.append(time.perf_counter_ns())

    pipe = Pipeline(cfg, rules, pose_source="legs", on_liftoff=on_liftoff)
    decoder = StreamDecoder("<bench>")
    order = RecordOrder(SERIAL_REORDER_WINDOW_NS, CLOCK_RESTART_NS)
    prof = cProfile.Profile() if profile else None
    feeds: list[tuple[int, int, int, int]] = []  # records, wall ns, cpu ns, decisions
    per_leg_ns: list[int] = []
    gc.collect()
    gc.freeze()
    for part in chunks_of(data, piece):
        for rec in decoder.feed(part):
            order.push(rec)
        recs = [r for r, _ in order.ready()]
        if not recs:
            continue
        n_dec = len(dec_stamps)
        if prof is not None:
            prof.enable()
        c0 = time.thread_time_ns()
        w0 = time.perf_counter_ns()
        pipe.feed(recs)
        w1 = time.perf_counter_ns()
        c1 = time.thread_time_ns()
        if prof is not None:
            prof.disable()
        made = len(dec_stamps) - n_dec
        feeds.append((len(recs), w1 - w0, c1 - c0, made))
        per_leg_ns.extend(s - w0 for s in dec_stamps[n_dec:])
    rest = [r for r, _ in order.drain()]
    pipe.feed(rest)
    # The decisions must be those of a rebuild (one feed of the whole ordered log).
    records, _ = decode_bytes(data)
    ref = DecisionRecorder(cfg.footholds)
    ref_pipe = Pipeline(cfg, rules, pose_source="legs", on_liftoff=ref)
    ordered = RecordOrder(SERIAL_REORDER_WINDOW_NS, CLOCK_RESTART_NS)
    for rec in records:
        ordered.push(rec)
    ref_pipe.feed([r for r, _ in ordered.ready()] + [r for r, _ in ordered.drain()])
    same = (len(ref.decisions) == len(recorder.decisions) and all(
        a.t_ns == b.t_ns and a.leg == b.leg and a.cred_l == b.cred_l
        and np.array_equal(a.chosen_m, b.chosen_m, equal_nan=True)
        for a, b in zip(ref.decisions, recorder.decisions, strict=True)))
    a_map, b_map = pipe.base_map, ref_pipe.base_map
    same_map = (a_map is not None and b_map is not None and a_map.origin_index
                == b_map.origin_index and np.array_equal(a_map.cells.view(np.uint8),
                                                         b_map.cells.view(np.uint8)))
    if prof is not None:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(profile)
    arr = np.array(feeds, dtype=np.int64)
    return {"feeds": arr, "per_leg_ns": np.array(per_leg_ns, dtype=np.int64),
            "decisions": len(recorder.decisions), "same_decisions": same,
            "same_map": same_map}


def _ms(values: np.ndarray) -> str:
    if not len(values):
        return "-"
    p50, p99 = np.percentile(values, [50, 99]) * 1e-6
    return f"p50 {p50:.3f} / p99 {p99:.3f} / max {values.max() * 1e-6:.3f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of walk")
    ap.add_argument("--piece", type=int, default=32, help="bytes per read of the decoder")
    ap.add_argument("--profile", type=int, default=0,
                    help="print cProfile's top N (cumulative) of every feed")
    args = ap.parse_args()
    t0 = time.perf_counter()
    r = run(args.duration, args.piece, args.profile)
    feeds = r["feeds"]
    assert isinstance(feeds, np.ndarray)
    lift = feeds[feeds[:, 3] > 0]
    other = feeds[feeds[:, 3] == 0]
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"{len(feeds)} feeds, {int(feeds[:, 0].sum())} records, "
          f"{r['decisions']} decisions, decisions identical to a rebuild: {r['same_decisions']}, "
          f"map identical: {r['same_map']}"
          f" ({time.perf_counter() - t0:.1f} s)")
    print(f"feeds without a lift-off ({len(other)}): records p50 "
          f"{np.median(other[:, 0]):.0f}; wall {_ms(other[:, 1])}; CPU {_ms(other[:, 2])}")
    print(f"lift-off feeds ({len(lift)}): records p50 {np.median(lift[:, 0]):.0f}; "
          f"wall {_ms(lift[:, 1])}; CPU {_ms(lift[:, 2])}")
    print(f"feed start to each leg's decision (wall): {_ms(r['per_leg_ns'])}")


if __name__ == "__main__":
    main()
