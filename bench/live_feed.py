"""`aigtool live`'s host loop in one process, on a virtual clock: the CPU cost of each feed.

The virtual robot's frames (``aigtool simulate --serial``'s, without scan requests) arrive at
their robot time divided by the speed. The host loop is the live session's own code
(:meth:`LiveSession._take` and :meth:`LiveSession._apply`: decoder, order rule, pipeline,
footholds stage, the JSON line): whenever it is free it takes every frame that has arrived,
and the CPU time of this thread that the turn costs (``thread_time``) moves the virtual clock
on. A decision's latency is the virtual time from its foot frame's arrival to its JSON line.
CPU time is what carries over from this shared machine to a quiet one: the figures are those
of a quiet machine whose single loop gets a whole core, without the pty's own delay (about
0.05 ms) and without the snapshots' forks.

Checked on the way: the session's decisions and final map equal a rebuild's (the records of
the same frames in one feed), bit for bit.

    python bench/live_feed.py                       # 30 s of the parcours walk at 10x
    python bench/live_feed.py --speed 1 --profile 25
    python bench/live_feed.py --duration 10 --repeats 1 --profile 40 --profile-decisions
    python bench/live_feed.py --duration 30 --repeats 1 --stages   # CPU per stage per turn
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

if not os.environ.get("PYTHONPATH"):  # PYTHONPATH=<another checkout> measures that one
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aigtool.config import Config  # noqa: E402
from aigtool.footholds import DecisionRecorder  # noqa: E402
from aigtool.ingest.order import CLOCK_RESTART_NS, RecordOrder  # noqa: E402
from aigtool.ingest.serial import FrameType, decode_bytes  # noqa: E402
from aigtool.live.session import (  # noqa: E402
    SERIAL_REORDER_WINDOW_NS,
    LiveOptions,
    LiveSession,
    warm_up,
)
from aigtool.pipeline import Pipeline  # noqa: E402
from aigtool.rules import load_rules  # noqa: E402
from aigtool.sim.simulate import settings_from_config  # noqa: E402
from aigtool.sim.stream import VirtualRobot  # noqa: E402


class _Line:
    """The serial line of an emulated session: scan requests are counted, not sent."""

    def __init__(self) -> None:
        self.sent = 0

    def send(self, frame: bytes) -> bool:
        self.sent += 1
        return True


STAGES = (
    ("aigtool.live.session", "LiveSession", "_take", "live: decode and order"),
    ("aigtool.pipeline", "Pipeline", "_feed_segment", "pipeline: one segment, all of it"),
    ("aigtool.chunk.columns", "Splitter", "split", "chunk: split into columns"),
    ("aigtool.chunk.columns", "FootColumns", "detect", "chunk/robot: foot contacts"),
    ("aigtool.pipeline", None, "detect_contacts", "fastpath: foot contacts"),
    ("aigtool.chunk.columns", "JointColumns", "samples", "chunk/robot: legs' kinematics"),
    ("aigtool.robot.posestate", "PoseState", "leg_poses", "robot: leg odometry and IMU"),
    ("aigtool.robot.posestate", "PoseState", "stance_before", "  leg odometry: stance before"),
    ("aigtool.robot.pose", "RestDetector", "update", "  leg odometry: rest detector"),
    ("aigtool.robot.posestate", None, "stance_plane_rp", "  leg odometry: stance plane"),
    ("aigtool.robot.attitude", "ImuAttitude", "update", "  leg odometry: IMU attitude"),
    ("aigtool.robot.posestate", "PoseState", "_relevel_js", "  leg odometry: relevel"),
    ("aigtool.robot.pose", "LegOdometry", "update", "  leg odometry: the fit"),
    ("aigtool.robot.posestate", "PoseState", "advance", "robot: motion status, path"),
    ("aigtool.chunk.measure", "Measurements", "head_ranges", "chunk/robot: head rays"),
    ("aigtool.chunk.measure", "Measurements", "foot_contacts", "chunk: foot batches, lift-offs"),
    ("aigtool.pipeline", None, "foot_batches", "fastpath: foot batches, lift-offs"),
    ("aigtool.robot.posestate", "PoseState", "previous_stance", "  foot batches: stance before"),
    ("aigtool.robot.posestate", "PoseState", "feet_before", "  foot batches: soles before"),
    ("aigtool.robot.posestate", "SegmentPoses", "latest", "  foot batches etc.: poses before"),
    ("aigtool.chunk.batches", "Batches", "table", "chunk: batch table"),
    ("aigtool.pipeline", None, "batch_table", "fastpath: batch table"),
    ("aigtool.pipeline", "Pipeline", "_run", "pipeline: barriers, grid, decisions"),
    ("aigtool.pipeline", None, "integrate_batches", "grid: integrate batches"),
    ("aigtool.live.session", "LiveSession", "_on_liftoff", "live: decisions with their lines"),
    ("aigtool.footholds", None, "foot_map", "footholds: foot map L"),
    ("aigtool.footholds", None, "decide_at", "footholds: L and eq. 4-6, one call"),
    ("aigtool.footholds", None, "decide", "footholds: eq. 4-6"),
    ("aigtool.live.session", None, "decision_rows", "report: decision row"),
    ("aigtool.live.session", None, "decision_json_line", "report: JSON line"),
    ("aigtool.live.session", None, "json_line", "live: JSON line"),
)


class _Stages:
    """CPU-time timers around the stages of :data:`STAGES`, summed per turn of the loop."""

    def __init__(self) -> None:
        import importlib

        self.turn: dict[str, int] = {}
        self.sums: dict[bool, dict[str, list[int]]] = {False: {}, True: {}}
        self.turns = {False: 0, True: 0}
        for module, owner_name, attr, label in STAGES:
            mod = importlib.import_module(module)
            owner = getattr(mod, owner_name) if owner_name else mod
            if hasattr(owner, attr):  # another checkout may lack a stage
                setattr(owner, attr, self._timed(getattr(owner, attr), label))

    def _timed(self, fn: Any, label: str) -> Any:
        turn = self.turn

        def timed(*args: Any, **kwargs: Any) -> Any:
            t = time.thread_time_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                turn[label] = turn.get(label, 0) + time.thread_time_ns() - t
        return timed

    def end_turn(self, decided: bool) -> None:
        self.turns[decided] += 1
        for label, ns in self.turn.items():
            self.sums[decided].setdefault(label, []).append(ns)
        self.turn.clear()

    def print(self) -> None:
        for decided in (False, True):
            n = self.turns[decided]
            print(f"stages, turns {'with' if decided else 'without'} decisions ({n}): "
                  "mean CPU per turn (median where the stage runs)")
            for _, _, _, label in STAGES:
                v = self.sums[decided].get(label)
                if v:
                    print(f"  {label:38s} {sum(v) / max(n, 1) / 1e3:8.1f} us "
                          f"({np.median(v) / 1e3:.1f} us in {len(v)} turns)")


def _session(cfg: Config, rules: Any, emitted: list[int]) -> LiveSession:
    """Return a live session ready to take bytes, without a port (scan requests counted)."""
    with tempfile.TemporaryDirectory(prefix="aigtool-live-feed-") as tmp:
        session = LiveSession(LiveOptions(port="<emulated>", out_dir=Path(tmp)), cfg, rules,
                              emit=lambda _line: emitted.append(time.thread_time_ns()),
                              say=lambda _msg: None)
    session.pipe = Pipeline(cfg, rules, pose_source="legs", on_liftoff=session._on_liftoff)
    session._line = _Line()  # type: ignore[assignment]
    return session


def run(frames: list[tuple[int, int, bytes]], speed: float | None,
        profiles: list[cProfile.Profile] | None = None,
        stages: _Stages | None = None, prof_decisions_only: bool = False) -> dict[str, Any]:
    """Return the turns and decisions of one emulated session (see the module docstring).

    `speed` None: one frame per turn (fixed turns, comparable between runs); else the
    virtual clock at `speed` x real time. `profiles` collects a cProfile of every turn (of
    every turn with decisions when `prof_decisions_only`).
    """
    cfg = Config()
    rules = load_rules(None)
    t0 = frames[0][0]
    arrival = np.array([(t - t0) / (speed or 1.0) for t, _, _ in frames])  # virtual ns
    feet_arrival = {t: a for (t, ftype, _), a in zip(frames, arrival.tolist(), strict=True)
                    if ftype == FrameType.FEET}
    emitted: list[int] = []
    session = _session(cfg, rules, emitted)
    turns: list[tuple[int, int, int]] = []  # frames, CPU ns, decisions
    to_decision: list[int] = []  # CPU ns from the turn's start to each decision's line
    nth: list[int] = []  # each decision's place among its turn's lines (0: the first)
    latency_ns: list[float] = []
    gc.collect()
    gc.freeze()
    now, i, n = 0.0, 0, len(frames)
    while i < n:
        now = max(now, float(arrival[i]))
        j = int(np.searchsorted(arrival, now, side="right")) if speed else i + 1
        data = b"".join(f[2] for f in frames[i:j])
        made = len(session.recorder.decisions)
        del emitted[:]
        if profiles is not None:
            turn_prof = cProfile.Profile()
            turn_prof.enable()
        c0 = time.thread_time_ns()
        session._take(data, time.monotonic_ns())
        session._apply(session.order.ready())
        c1 = time.thread_time_ns()
        if profiles is not None:
            turn_prof.disable()
        decisions = session.recorder.decisions[made:]
        if profiles is not None and (decisions or not prof_decisions_only):
            profiles.append(turn_prof)
        for k, (d, stamp) in enumerate(zip(decisions, emitted, strict=True)):
            to_decision.append(stamp - c0)
            nth.append(k)
            latency_ns.append(now + (stamp - c0) - feet_arrival[d.t_ns])
        turns.append((j - i, c1 - c0, len(decisions)))
        if stages is not None:
            stages.end_turn(bool(decisions))
        now += c1 - c0
        i = j
    session._apply(session.order.drain(), at_end=True)
    gc.unfreeze()
    same_decisions, same_map = _same_as_rebuild(
        b"".join(f[2] for f in frames), cfg, rules, session.recorder, session.pipe)
    return {"turns": np.array(turns, dtype=np.int64), "latency_ns": np.array(latency_ns),
            "to_decision_ns": np.array(to_decision, dtype=np.int64),
            "nth": np.array(nth, dtype=np.int64),
            "decisions": len(session.recorder.decisions), "same_decisions": same_decisions,
            "same_map": same_map, "scan_requests": session._line.sent}  # type: ignore[attr-defined]


def _same_as_rebuild(data: bytes, cfg: Config, rules: Any, recorder: DecisionRecorder,
                     pipe: Pipeline) -> tuple[bool, bool]:
    """Return whether the session's decisions and map equal those of one feed of `data`."""
    records, _ = decode_bytes(data)
    ref = DecisionRecorder(cfg.footholds)
    ref_pipe = Pipeline(cfg, rules, pose_source="legs", on_liftoff=ref)
    order = RecordOrder(SERIAL_REORDER_WINDOW_NS, CLOCK_RESTART_NS)
    for rec in records:
        order.push(rec)
    ref_pipe.feed([r for r, _ in order.ready()] + [r for r, _ in order.drain()])
    same = len(ref.decisions) == len(recorder.decisions) and all(
        a.t_ns == b.t_ns and a.leg == b.leg and a.cred_l == b.cred_l
        and a.scan_request == b.scan_request
        and a.chosen_m.tobytes() == b.chosen_m.tobytes()
        for a, b in zip(ref.decisions, recorder.decisions, strict=True))
    a_map, b_map = pipe.base_map, ref_pipe.base_map
    same_map = (a_map is not None and b_map is not None
                and a_map.origin_index == b_map.origin_index
                and a_map.cells.tobytes() == b_map.cells.tobytes())
    return same, same_map


def _ms(values: np.ndarray) -> str:
    if not len(values):
        return "-"
    p50, p99 = np.percentile(values, [50, 99]) * 1e-6
    return f"p50 {p50:.3f} / p99 {p99:.3f} / max {values.max() * 1e-6:.3f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of walk")
    ap.add_argument("--speed", type=float, default=None,
                    help="the virtual clock at this time factor (default: one frame per turn)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="sessions; each turn's figure is its least CPU time over them")
    ap.add_argument("--profile", type=int, default=0,
                    help="print cProfile's top N (cumulative) of the loop's turns")
    ap.add_argument("--profile-sort", default="cumulative",
                    help="with --profile: pstats' sort key (cumulative, tottime, ...)")
    ap.add_argument("--profile-decisions", action="store_true",
                    help="with --profile: only the turns with decisions")
    ap.add_argument("--stages", action="store_true",
                    help="print the CPU time of each stage per turn (timers around them)")
    args = ap.parse_args()
    w0 = time.perf_counter()
    cfg = Config()
    warm_up(load_rules(None))
    robot = VirtualRobot(settings_from_config(cfg, "parcours", duration_s=args.duration), cfg)
    frames = robot.frames_next(robot.frames_total)
    profiles: list[cProfile.Profile] | None = [] if args.profile else None
    stages = _Stages() if args.stages else None
    runs = [run(frames, args.speed, profiles, stages, args.profile_decisions)
            for _ in range(max(args.repeats, 1))]
    if profiles:
        pstats.Stats(*profiles).sort_stats(args.profile_sort).print_stats(args.profile)
    r = runs[0]
    if args.speed is None:  # fixed turns: the least CPU time of each over the runs
        turns = r["turns"].copy()
        turns[:, 1] = np.min([x["turns"][:, 1] for x in runs], axis=0)
        to_dec = np.min([x["to_decision_ns"] for x in runs], axis=0)
        how = f"one frame per turn, least CPU time of {len(runs)} runs"
    else:
        turns, to_dec = r["turns"], r["to_decision_ns"]
        how = f"virtual clock at {args.speed:g}x"
    lift = turns[turns[:, 2] > 0]
    other = turns[turns[:, 2] == 0]
    same = all(x["same_decisions"] and x["same_map"] for x in runs)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"{args.duration:g} s of walk, {how}: {int(turns[:, 0].sum())} frames in "
          f"{len(turns)} turns, {r['decisions']} decisions, {r['scan_requests']} scan requests;"
          f" decisions and map identical to a rebuild: {same} "
          f"({time.perf_counter() - w0:.1f} s)")
    print(f"turns without a decision ({len(other)}): frames p50 {np.median(other[:, 0]):.0f}; "
          f"CPU {_ms(other[:, 1])}")
    print(f"turns with decisions ({len(lift)}): frames p50 {np.median(lift[:, 0]):.0f}; "
          f"CPU {_ms(lift[:, 1])}")
    print(f"turn start to each leg's JSON line (CPU): {_ms(to_dec)}")
    for k in range(int(r["nth"].max()) + 1 if len(r["nth"]) else 0):
        print(f"  the turn's line {k + 1} ({int((r['nth'] == k).sum())}): "
              f"{_ms(to_dec[r['nth'] == k])}")
    if stages is not None:
        stages.print()
    if args.speed is not None:
        print(f"decision latency per leg, foot frame's arrival to its JSON line (virtual clock):"
              f" {_ms(r['latency_ns'])}")


if __name__ == "__main__":
    main()
