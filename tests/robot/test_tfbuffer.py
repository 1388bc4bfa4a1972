"""TfBuffer: interpolated lookups, chains through the common ancestor, limits, names, cycles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aigtool.robot.tfbuffer import (
    EXTRAPOLATION,
    GAP,
    NOT_CONNECTED,
    TfBuffer,
    TfCycleError,
    norm_frame,
)
from aigtool.robot.transforms import matrix_to_rpy, rpy_to_quat_xyzw

S = 1_000_000_000


def yaw_q(yaw: float) -> np.ndarray:
    return rpy_to_quat_xyzw([0.0, 0.0, yaw])


def rotating() -> TfBuffer:
    """base -> turn rotating about z at 0.8 rad/s and sliding along x at 1 m/s, 10 Hz."""
    buf = TfBuffer(max_gap_ns=S // 2, max_extrapolation_ns=S // 20)
    for k in range(11):
        t = k * 0.1
        buf.add("base", "turn", np.array([t, 0.0, 0.0]), yaw_q(0.8 * t), False, k * S // 10, k)
    buf.add("turn", "laser", np.array([0.5, 0.0, 0.0]), yaw_q(0.0), True, 0, 0)
    return buf


def test_a_rotating_transform_interpolates_at_mid_stamp() -> None:
    buf = rotating()
    m, why = buf.lookup("base", "turn", int(0.35 * S))
    assert why == "" and m is not None
    assert matrix_to_rpy(m[:3, :3])[2] == pytest.approx(0.8 * 0.35, abs=1e-12)
    assert m[:3, 3] == pytest.approx([0.35, 0.0, 0.0], abs=1e-12)
    # through a static child: the laser 0.5 m ahead of the turning frame
    m, _ = buf.lookup("base", "laser", int(0.35 * S))
    yaw = 0.8 * 0.35
    assert m[:3, 3] == pytest.approx([0.35 + 0.5 * math.cos(yaw), 0.5 * math.sin(yaw), 0.0],
                                     abs=1e-12)
    # the inverse direction is the inverse transform
    inv, _ = buf.lookup("laser", "base", int(0.35 * S))
    assert inv @ m == pytest.approx(np.eye(4), abs=1e-12)


def test_the_nearest_sample_holds_within_the_extrapolation_limit_only() -> None:
    buf = rotating()
    m, why = buf.lookup("base", "turn", int(1.04 * S))
    assert why == "" and m[:3, 3] == pytest.approx([1.0, 0.0, 0.0])
    assert buf.lookup("base", "turn", int(1.06 * S)) == (None, EXTRAPOLATION)
    assert buf.lookup("base", "turn", -int(0.06 * S)) == (None, EXTRAPOLATION)


def test_a_gap_longer_than_the_limit_drops_the_stamps_inside_it() -> None:
    buf = TfBuffer(max_gap_ns=S // 2)
    for t in (0.0, 0.1, 1.0):
        buf.add("a", "b", np.zeros(3), yaw_q(t), False, int(t * S))
    assert buf.lookup("a", "b", int(0.05 * S))[1] == ""
    assert buf.lookup("a", "b", int(0.5 * S)) == (None, GAP)
    assert buf.lookup("a", "b", S)[1] == ""  # on the sample itself


def test_siblings_join_through_their_common_ancestor() -> None:
    buf = TfBuffer()
    buf.add("base_link", "laser", np.array([0.2, 0.0, 0.1]), yaw_q(0.0), True, 0)
    buf.add("base_link", "camera", np.array([0.1, 0.3, 0.0]), yaw_q(math.pi / 2), True, 0)
    assert buf.chain("camera", "laser") == ["camera", "base_link", "laser"]
    m, _ = buf.lookup("camera", "laser", 0)
    # the laser at (0.2, 0, 0.1) in base_link is (-0.3, -0.1, 0.1) in the camera turned by 90 deg
    assert m[:3, 3] == pytest.approx([-0.3, -0.1, 0.1], abs=1e-12)
    assert buf.chain("laser", "laser") == ["laser"]
    assert buf.lookup("laser", "elsewhere", 0) == (None, NOT_CONNECTED)


def test_names_lose_leading_slashes_and_the_prefix_on_both_sides() -> None:
    assert norm_frame("//unit_base") == "unit_base"
    assert norm_frame("/robot1/laser", "/robot1/") == "laser"
    assert norm_frame("robot2/laser", "robot1") == "robot2/laser"
    buf = TfBuffer(prefix="robot1")
    buf.add("/robot1/unit_base", "robot1/laser", np.zeros(3), yaw_q(0.0), True, 0)
    assert buf.chain("/unit_base", "laser") == ["unit_base", "laser"]


def test_a_cycle_names_a_frame_on_it() -> None:
    buf = TfBuffer()
    for parent, child in (("a", "b"), ("b", "c"), ("c", "a"), ("x", "y")):
        buf.add(parent, child, np.zeros(3), yaw_q(0.0), True, 0)
    with pytest.raises(TfCycleError, match="cycle through frame '[abc]'"):
        buf.check_cycles()


def test_upto_sees_only_the_samples_before_a_record() -> None:
    buf = rotating()
    # a reading at record position 3 (after the samples of records 0..2) at stamp 0.26 s
    assert buf.lookup("base", "turn", int(0.26 * S), upto=3) == (None, EXTRAPOLATION)
    m, why = buf.lookup("base", "turn", int(0.23 * S), upto=3)
    assert why == "" and m[:3, 3] == pytest.approx([0.2, 0.0, 0.0])
    m, _ = buf.lookup("base", "turn", int(0.25 * S))
    assert m[:3, 3] == pytest.approx([0.25, 0.0, 0.0])


def test_a_second_parent_is_ignored_and_counted() -> None:
    buf = TfBuffer()
    buf.add("a", "b", np.zeros(3), yaw_q(0.0), True, 0)
    buf.add("c", "b", np.ones(3), yaw_q(0.0), True, 0)
    assert buf.parent_of("b") == "a" and buf.edges["b"].conflicts == 1
