"""The read path on arrays: one pass for `info`, the split of records a kind at a time.

docs/pipeline.md ("The stages in the code") and docs/performance.md ("Build speed"): the
record pass gathers the message times `info` reports (so a log is read once), the pipeline's
:class:`~aigtool.chunk.Splitter` splits a segment a record kind at a time on arrays, and the
dry run of `info`'s prediction leaves the leg odometry out. Each gives what the slower way gave.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aigtool.build import read_log, read_records
from aigtool.chunk.columns import COLUMN_MIN, SegmentColumns, Splitter
from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.detect import open_log
from aigtool.ingest.msgtimes import MessageTimes
from aigtool.ingest.records import FootForce, JointState, Range, Record
from aigtool.ingest.ros import reader as ros_reader
from aigtool.ingest.table import RecordTable
from aigtool.robot.tf import TfTree

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = [ROOT / "sample_logs" / "parcours" / name
           for name in ("parcours.mcap", "parcours_ros2", "parcours.bag", "parcours.serial")]
DATA = ROOT / "tests" / "data"
REAL = Path("/work/shared/realdata")
# The 10-minute walks of bench/build_speed.py, where a run kept them (AIGTOOL_WALK=DIR)
_WALK = Path(os.environ.get("AIGTOOL_WALK", "/nonexistent"))
WALKS = [_WALK / name for name in ("parcours.mcap", "parcours_ros2", "parcours.bag",
                                   "parcours.serial") if (_WALK / name).exists()]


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
        out.append((name, list(col.seq), [_rec_key(r) for r in col.rec]))
    out.append([_rec_key(r) for r in c.scan_requests])
    return out


def _rec_key(r: Record, flags: bool = True) -> tuple[object, ...]:
    """A record by value: its type, and each field (arrays by dtype, shape, bytes, flags)."""
    out: list[object] = [type(r).__name__]
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if isinstance(v, np.ndarray):
            out.append((v.dtype.str, v.shape, v.tobytes(), v.flags.writeable and flags))
        else:
            out.append((type(v).__name__, v))
    return tuple(out)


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
    table = read_log(SAMPLES[0], cfg).ordered[:40_000]
    assert isinstance(table, RecordTable)
    streams = [read_log(SAMPLES[3], cfg).ordered[:40_000], _odd_records(), table,
               _odd_table(table[:5_000])]
    for records in streams:
        splitter = Splitter(source, cfg.pose.world_frame, cfg.pose.body_frame, tf)
        for size in (COLUMN_MIN, 1_000, 20_000):
            for start in range(0, len(records), size):
                seg = records[start:start + size]
                want = _columns(splitter._split_loop(list(seg)))
                assert want == _columns(splitter._split_columns(seg)), (size, start)
                assert want == _columns(splitter.split(seg)), (size, start)


def _odd_table(table: RecordTable) -> RecordTable:
    """A table whose kinds mix Rows and plain records: each kind must take the slower way."""
    odd = _odd_records()[:2_000]
    both = RecordTable.concat([table, RecordTable([odd])])
    t = both.t_ns()
    return both.take(np.argsort(t, kind="stable"))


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


def _read_whole(log: Path) -> tuple[object, ...]:
    """Everything a build takes from reading a log: records in order, counts, usage, defects."""
    cfg = Config()
    try:
        with open_log(log, cfg=cfg) as reader:
            data = read_records(reader)
            usage = {k: (u.records, dict(u.skipped)) for k, u in reader.usage.items()}
    except IngestError as exc:
        return ("refused", str(exc))
    return (type(data.ordered) is RecordTable, [_rec_key(r, flags=False) for r in data.ordered],
            data.late, data.format, dataclasses.asdict(data.defects),
            dataclasses.asdict(data.counts), data.account, usage)


def _no_batch(*args: object) -> object:
    dec, _batch, usage, resolved = _MAKE_DECODERS(*args)
    return dec, None, usage, resolved


_MAKE_DECODERS = ros_reader.make_decoders


@pytest.mark.parametrize("log", [*_logs(), *WALKS], ids=lambda p: p.name)
def test_the_columns_give_what_the_one_by_one_way_gives(log: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    # The batch decoder's Rows through the order, the backwards count and the account (a
    # table) against every message decoded one by one into a list of records.
    fast = _read_whole(log)
    monkeypatch.setattr(ros_reader, "make_decoders", _no_batch)
    slow = _read_whole(log)
    assert fast[1:] == slow[1:]
    if slow[0] != "refused" and log.suffix != ".serial" and slow[1]:
        assert fast[0] is True  # the ROS formats give tables


def test_a_table_is_a_sequence_of_the_records_it_holds() -> None:
    table = read_log(SAMPLES[0], Config()).ordered
    assert isinstance(table, RecordTable)
    records = list(table)
    assert len(records) == len(table) > 70_000
    for i in (0, 1, 5_000, -1, len(table) // 2):
        assert table[i] is not None and _rec_key(table[i]) == _rec_key(records[i])
    sub = table[100:5_100:7]
    assert [_rec_key(r) for r in sub] == [_rec_key(r) for r in records[100:5_100:7]]
    assert sub.t_ns().tolist() == [r.t_ns for r in records[100:5_100:7]]
    assert table.sources() == {s: n for s, n in
                               Counter(r.source for r in records).items()}


@pytest.mark.parametrize("damage", ["none", "garbage", "cut"])
def test_a_capture_read_as_columns_gives_the_records_of_the_list_decoder(
        tmp_path: Path, damage: str) -> None:
    from aigtool.ingest.order import CLOCK_RESTART_NS, sorted_records
    from aigtool.ingest.serial import decode_bytes

    data = SAMPLES[3].read_bytes()
    if damage == "garbage":  # bytes to skip and a frame CRC broken, mid-capture
        k = len(data) // 3
        data = data[:k] + b"\x00garbage\xff" * 50 + data[k:k + 40] + b"\x13" + data[k + 41:]
    elif damage == "cut":
        data = data[: len(data) * 2 // 3 + 7]
    log = tmp_path / "capture.serial"
    log.write_bytes(data)
    records, stats = decode_bytes(data, str(log))
    assert (stats.bytes_skipped > 0) == (damage != "none")
    want, late = sorted_records(records, 0, CLOCK_RESTART_NS)
    times = MessageTimes()
    with open_log(log, cfg=Config()) as reader:
        got = read_records(reader, times)
        usage = {k: u.records for k, u in reader.usage.items()}
        assert reader.defects.frames_decoded == stats.frames_decoded
        assert reader.defects.bytes_skipped == stats.bytes_skipped
        assert reader.defects.crc_errors == stats.crc_errors
    assert isinstance(got.ordered, RecordTable)
    assert got.late == late
    assert [_rec_key(r) for r in got.ordered] == [_rec_key(r) for r in want]
    frames: dict[str, list[int]] = {}
    from aigtool.ingest.serial import frame_type_of
    for r in records:
        if frame_type_of(r) is not None:
            frames.setdefault(r.source, []).append(r.t_ns)
    assert usage == {k: len(v) for k, v in frames.items()}
    assert {k: v.tolist() for k, v in times.arrays().items()} == frames
