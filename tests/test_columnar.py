"""The read path on arrays: one pass for `info`, the split of records a kind at a time.

docs/pipeline.md ("The stages in the code") and docs/performance.md ("Build speed"): the
record pass gathers the message times `info` reports (so a log is read once), the pipeline's
:class:`~aigtool.chunk.Splitter` splits a segment a record kind at a time on arrays, and the
dry run of `info`'s prediction leaves the leg odometry out. Each gives what the slower way gave.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aigtool.build import read_log
from aigtool.chunk.columns import COLUMN_MIN, SegmentColumns, Splitter
from aigtool.config import Config
from aigtool.ingest.detect import open_log
from aigtool.ingest.msgtimes import MessageTimes
from aigtool.ingest.records import FootForce, JointState, Range, Record
from aigtool.robot.tf import TfTree

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = [ROOT / "sample_logs" / "parcours" / name
           for name in ("parcours.mcap", "parcours_ros2", "parcours.bag", "parcours.serial")]
DATA = ROOT / "tests" / "data"
REAL = Path("/work/shared/realdata")


def _logs() -> list[Path]:
    logs = [*SAMPLES, DATA / "rosbags_rs_test_bag_mcap", DATA / "rosbag2_talker_sqlite3",
            DATA / "rosbag2_bag_v2_test_bag_multiple_connections.bag"]
    if REAL.exists():  # the real logs, where they are on this machine
        logs += sorted(REAL.glob("ros1/*.bag"))[:3] + sorted(REAL.glob("derived/mcap_variants/*"))
    return logs


@pytest.mark.parametrize("log", _logs(), ids=lambda p: p.name)
def test_the_record_pass_gathers_the_message_times_message_times_gives(log: Path) -> None:
    cfg = Config()
    with open_log(log, cfg=cfg) as reader:
        expected: dict[str, list[int]] = {}
        for topic, t in reader.message_times():
            expected.setdefault(topic, []).append(t)
        times = MessageTimes()
        n = sum(len(b) for b in reader.record_blocks(times))
        plain = sum(len(b) for b in reader.record_blocks())
    got = {k: v.tolist() for k, v in times.arrays().items()}
    assert got == expected
    assert n == plain


def test_a_damaged_log_gives_the_same_times_and_notes_in_one_pass(tmp_path: Path) -> None:
    src = SAMPLES[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src[: len(src) * 2 // 3])
    from aigtool.commands.info import command
    out = CliRunner().invoke(command, [str(cut), "--json", "--no-predict"],
                             catch_exceptions=False)
    assert out.exit_code == 0, out.output
    rep = json.loads(out.output)
    with open_log(cut, cfg=Config()) as reader:
        counts: dict[str, int] = {}
        for topic, _t in reader.message_times():
            counts[topic] = counts.get(topic, 0) + 1
        for _block in reader.record_blocks():
            pass
        notes = list(reader.defects.notes)
    assert rep["defects"]["notes"] == notes and notes
    rates = {t["name"]: t for t in rep["topics"]}
    for topic, n in counts.items():
        assert rates[topic]["first_ns"] is not None and n > 0


def _columns(c: SegmentColumns) -> list[object]:
    out: list[object] = []
    for name in ("feet", "joints", "head", "imu", "poses"):
        col = getattr(c, name)
        for f in col.__dataclass_fields__:
            v = getattr(col, f)
            a = np.array(list(v)) if len(v) else np.zeros(0)
            out.append((name, f, a.dtype.str, a.shape, a.tobytes()))
    for name in ("head_ranges", "frame_readings"):
        col = getattr(c, name)
        out.append((name, list(col.seq), [id(r) for r in col.rec]))
    out.append([id(r) for r in c.scan_requests])
    return out


def _odd_records() -> list[Record]:
    """Records the arrays must treat as the loop does: a foot of no leg, two joint layouts."""
    legs = read_log(SAMPLES[0], Config()).ordered[:3000]
    odd: list[Record] = []
    for i, r in enumerate(legs):
        odd.append(r)
        if i % 97 == 0:
            odd.append(FootForce(r.t_ns, "XX", np.array([0.0, 0.0, 9.0]), "/foot/XX"))
        if i % 131 == 0:
            odd.append(JointState(r.t_ns, ("head_tilt", "head_pan"), np.array([0.2, -0.1]),
                                  "/head"))
        if i % 211 == 0:
            odd.append(Range(r.t_ns, "laser", "mast_link", 1.5, 0.1, 4.0, 0.0, "/mast"))
    return odd


@pytest.mark.parametrize("source", ["legs", "tf", "odometry"])
def test_the_split_on_arrays_equals_the_loop(source: str) -> None:
    cfg = Config()
    tf = TfTree()
    tf.set("base_link", "mast_link", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), True)
    streams = [read_log(SAMPLES[3], cfg).ordered[:40_000], _odd_records()]
    for records in streams:
        splitter = Splitter(source, cfg.pose.world_frame, cfg.pose.body_frame, tf)
        for size in (COLUMN_MIN, 1_000, 20_000):
            for start in range(0, len(records), size):
                seg = records[start:start + size]
                assert _columns(splitter._split_loop(seg)) == \
                    _columns(splitter._split_columns(seg)), (size, start)


def test_the_dry_run_counts_what_the_build_counts(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    # The first 3 s of the sample walk without joint states: readings there have no pose
    # (counted), the dry run must see that without running the leg odometry.
    from aigtool.build import run_build
    from aigtool.chunk.predict import predict_build
    from aigtool.ingest.writers import write_log
    from aigtool.rules import load_rules

    cfg = Config()
    records = read_log(SAMPLES[0], cfg).ordered[:25_000]
    t0 = records[0].t_ns
    kept = [r for r in records if not (type(r) is JointState and r.t_ns < t0 + 3_000_000_000)]
    log = write_log(kept, tmp_path / "late_joints.mcap", "mcap", cfg=cfg)
    monkeypatch.chdir(tmp_path)
    pred = predict_build(log, cfg)
    assert pred["source"] == "legs"
    outcome = run_build(log, tmp_path / "out", cfg, load_rules(None), force=False)
    built = outcome.summary["sensors"]
    keys = ("readings", "used", "dropped_out_of_range", "dropped_no_pose",
            "dropped_no_geometry", "dropped_tf_gap", "dropped_tf_extrapolation")
    assert pred["sensors"] and any(c["dropped_no_pose"] or c["dropped_no_geometry"]
                                   for c in pred["sensors"].values())
    for name, counts in pred["sensors"].items():
        assert {k: counts[k] for k in keys} == {k: built[name][k] for k in keys}, name
