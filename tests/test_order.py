"""Record order: the live release rule and its offline equivalent agree exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.ingest.records import FootForce, JointState, Range, Record
from aigtool.pipeline import order_records, sorted_records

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
