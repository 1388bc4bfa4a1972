"""Record order: the live release rule and its offline equivalent agree exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.ingest.order import order_records, sorted_records
from aigtool.ingest.records import FootForce, JointState, Range, Record

W = 1_000


def make(kind: int, t: int) -> Record:
    if kind == 0:
        return JointState(t, ("a",), np.zeros(1))
    if kind == 1:
        return FootForce(t, "LF", np.zeros(3))
    return Range(t, "laser", "laser_link", 1.0, 0.2, 5.0)


records_st = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 5_000)), max_size=60)


@settings(max_examples=300, deadline=None)
@given(records_st)
def test_offline_order_equals_live_release_rule(items: list[tuple[int, int]]) -> None:
    recs = [make(k, t) for k, t in items]
    late = [0]
    live = list(order_records(recs, W, late))
    offline, n_late = sorted_records(recs, W)
    assert [id(r) for r in live] == [id(r) for r in offline]
    assert n_late == late[0]
    assert len(live) + n_late == len(recs)


def test_ties_go_by_kind_then_arrival() -> None:
    r1 = Range(5, "laser", "laser_link", 1.0, 0.2, 5.0)
    j1 = JointState(5, ("a",), np.zeros(1))
    j2 = JointState(5, ("b",), np.zeros(1))
    f1 = FootForce(5, "LF", np.zeros(3))
    out, late = sorted_records([r1, j1, f1, j2])
    assert late == 0
    assert out == [j1, j2, f1, r1]


def test_a_record_far_behind_is_dropped_as_late() -> None:
    recs = [make(0, 0), make(0, 5_000), make(0, 10_000), make(0, 100)]
    out, late = sorted_records(recs, W)
    assert late == 1
    assert [r.t_ns for r in out] == [0, 5_000, 10_000]


def test_a_record_slightly_behind_is_reordered_not_dropped() -> None:
    recs = [make(0, 0), make(0, 900), make(0, 500)]
    out, late = sorted_records(recs, W)
    assert late == 0
    assert [r.t_ns for r in out] == [0, 500, 900]


def test_a_serial_capture_applies_the_stream_rule_window_zero(tmp_path) -> None:
    """Frames of one time may come in any order; a frame behind the newest time is late."""
    from aigtool.build import read_log
    from aigtool.config import load_config
    from aigtool.ingest.records import Imu
    from aigtool.ingest.serial import FootFrame, ImuFrame, JointFrame, encode_frame

    def frames(t: int) -> list[bytes]:
        return [encode_frame(FootFrame(t, np.zeros((6, 3)))),            # feet before ...
                encode_frame(ImuFrame(t, np.zeros(3), [0.0, 0.0, 9.81])),  # ... the IMU
                encode_frame(JointFrame(t, np.zeros(20)))]

    ms = 1_000_000
    data = b"".join(frames(100 * ms) + frames(120 * ms) + frames(110 * ms) + frames(140 * ms))
    path = tmp_path / "x.serial"
    path.write_bytes(data)
    log = read_log(path, load_config(None))
    # The frames at 110 ms came after those at 120 ms, which wait (the newest time) while
    # 110's foot frame, behind the newest, is applied at once: its IMU and encoder records,
    # arriving after it, would have to go before an applied record, and are late (2).
    assert log.late == 2
    times = [r.t_ns for r in log.ordered]
    assert times == sorted(times)
    assert times.count(110 * ms) == 6
    # Within one time: JointState, Imu, FootForce (docs/pipeline.md, "Record order"), whatever
    # the arrival.
    first = log.ordered[:8]
    assert [type(r).__name__ for r in first] == ["JointState", "Imu"] + ["FootForce"] * 6
    assert isinstance(first[1], Imu)
    # A ROS log's window would have put all of them in place.
    late = [0]
    assert len(list(order_records(log_records(path), late=late))) == 32 and late[0] == 0


def log_records(path):  # type: ignore[no-untyped-def]
    from aigtool.ingest.serial import decode_bytes

    return decode_bytes(path.read_bytes())[0]
