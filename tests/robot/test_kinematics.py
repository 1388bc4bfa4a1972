"""Leg kinematics: analytic poses, FK/IK round trips over the workspace, LAURON defaults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from aigtool.config import LEG_NAMES, Config
from aigtool.robot import JOINT_NAMES, RobotModel
from aigtool.robot.kinematics import (
    LEG_JOINT_NAMES,
    leg_angles_from_joint_state,
    leg_fk,
    leg_geometries,
    leg_ik,
    legs_fk,
    legs_ik,
    nominal_feet_m,
    wrap_angle,
)

CFG = Config()
LEGS = leg_geometries(CFG.robot)
MODEL = RobotModel.from_config(CFG.robot)


def test_joint_names_match_the_serial_protocol() -> None:
    from aigtool.ingest.serial import JOINT_NAMES as WIRE_NAMES

    assert JOINT_NAMES == WIRE_NAMES
    assert LEG_JOINT_NAMES == WIRE_NAMES[:18]
    assert LEG_JOINT_NAMES[:3] == ("LF_coxa", "LF_femur", "LF_tibia")


def test_straight_leg_points_along_the_mount_yaw() -> None:
    leg = LEGS[0]
    reach = leg.coxa_m + leg.femur_m + leg.tibia_m
    foot = leg_fk([0.0, 0.0, 0.0], leg)
    expect = np.array(leg.mount_m) + reach * np.array(
        [math.cos(leg.mount_yaw_rad), math.sin(leg.mount_yaw_rad), 0.0])
    np.testing.assert_allclose(foot, expect, atol=1e-15)


def test_horizontal_femur_vertical_tibia() -> None:
    leg = LEGS[3]  # RF
    foot = leg_fk([0.0, 0.0, math.pi / 2], leg)
    u = np.array([math.cos(leg.mount_yaw_rad), math.sin(leg.mount_yaw_rad), 0.0])
    expect = np.array(leg.mount_m) + (leg.coxa_m + leg.femur_m) * u - [0, 0, leg.tibia_m]
    np.testing.assert_allclose(foot, expect, atol=1e-15)


def test_positive_coxa_turns_counter_clockwise() -> None:
    leg = LEGS[1]  # LM points +y; turning it counter-clockwise moves the foot backwards (-x)
    foot = leg_fk([0.3, 0.0, 0.0], leg)
    assert foot[0] < leg.mount_m[0]


def test_femur_up_lifts_the_foot_and_tibia_flexion_lowers_it() -> None:
    leg = LEGS[0]
    base = leg_fk([0.0, 0.3, 1.5], leg)
    assert leg_fk([0.0, 0.4, 1.5], leg)[2] > base[2]
    assert leg_fk([0.0, 0.3, 1.7], leg)[2] < base[2]


leg_index = st.integers(0, 5)


@settings(max_examples=300, deadline=None)
@given(leg_index, st.floats(-1.0, 1.0), st.floats(-1.1, 1.3), st.floats(0.05, 2.6))
def test_ik_inverts_fk_over_the_workspace(i: int, q1: float, q2: float, q3: float) -> None:
    leg = LEGS[i]
    # A foot behind the coxa's vertical is the same point as one of the opposite coxa angle:
    # the workspace proper keeps the foot outward of the coxa joint.
    assume(leg.femur_m * math.cos(q2) + leg.tibia_m * math.cos(q2 - q3) > -leg.coxa_m + 0.01)
    q = np.array([q1, q2, q3])
    foot = leg_fk(q, leg)
    back, ok = leg_ik(foot, leg)
    assert bool(ok)
    np.testing.assert_allclose(back, q, atol=1e-7)
    np.testing.assert_allclose(leg_fk(back, leg), foot, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(leg_index, st.floats(-0.08, 0.08), st.floats(-0.05, 0.05), st.floats(-0.12, 0.12))
def test_fk_inverts_ik_around_the_nominal_stance(i: int, dx: float, dy: float,
                                                  dz: float) -> None:
    target = MODEL.nominal_feet_m[i] + [dx, dy, dz]
    q, ok = leg_ik(target, LEGS[i])
    assert bool(ok)
    np.testing.assert_allclose(leg_fk(q, LEGS[i]), target, atol=1e-12)


def test_out_of_reach_points_are_flagged_and_clamped_to_the_reach_sphere() -> None:
    leg = LEGS[0]
    far = np.array(leg.mount_m) + [2.0, 2.0, 0.0]
    q, ok = leg_ik(far, leg)
    assert not bool(ok)
    # The stretched leg points at the target.
    foot = leg_fk(q, leg)
    d_target = far - np.array(leg.mount_m)
    d_foot = foot - np.array(leg.mount_m)
    np.testing.assert_allclose(d_foot / np.linalg.norm(d_foot),
                               d_target / np.linalg.norm(d_target), atol=1e-9)
    assert abs(q[2]) < 1e-6


def test_joint_limits_make_a_point_unreachable() -> None:
    leg = LEGS[0]
    # Behind the mount: the coxa would have to turn by pi.
    behind = np.array(leg.mount_m) - 0.3 * np.array(
        [math.cos(leg.mount_yaw_rad), math.sin(leg.mount_yaw_rad), 0.0]) - [0, 0, 0.15]
    _, ok = leg_ik(behind, leg)
    assert not bool(ok)


def test_vectorised_all_legs() -> None:
    rng = np.random.default_rng(5)
    q = np.stack([rng.uniform(-0.5, 0.5, (7, 6)), rng.uniform(-0.5, 1.0, (7, 6)),
                  rng.uniform(0.3, 2.2, (7, 6))], -1)
    feet = legs_fk(q, LEGS)
    assert feet.shape == (7, 6, 3)
    back, ok = legs_ik(feet, LEGS)
    assert ok.shape == (7, 6) and ok.all()
    np.testing.assert_allclose(back, q, atol=1e-7)
    np.testing.assert_allclose(MODEL.feet_fk(q), feet)


def test_lauron_defaults_match_the_paper() -> None:
    feet = nominal_feet_m(CFG.robot)
    # Section II: about 70 cm between the footsteps lengthwise and across.
    assert feet[:, 0].max() - feet[:, 0].min() == pytest.approx(0.70)
    assert feet[:, 1].max() - feet[:, 1].min() == pytest.approx(0.70)
    assert CFG.robot.body_height_m <= 0.36
    assert CFG.robot.max_speed_mps == 0.3
    assert CFG.robot.mass_kg == 18.0
    # The nominal coxa angle is zero: each mount points at its nominal foothold.
    q, ok = MODEL.feet_ik(feet)
    assert ok.all()
    np.testing.assert_allclose(q[:, 0], 0.0, atol=1e-6)


def test_body_can_stand_36_cm_high() -> None:
    # Section II: "the maximum distance between body and ground is 36 cm".
    for leg in LEGS:
        u = np.array([math.cos(leg.mount_yaw_rad), math.sin(leg.mount_yaw_rad), 0.0])
        foot = np.array(leg.mount_m) + (leg.coxa_m + 0.10) * u - [0, 0, 0.36]
        assert bool(leg_ik(foot, leg)[1])


@pytest.mark.parametrize("step_m", [0.05, 0.10, 0.15])
def test_nominal_stance_reaches_steps_with_margin(step_m: float) -> None:
    # A stance stroke of +-7.5 cm (15 cm steps) and a foot on a level step_m higher or lower
    # than the body expects, with 2 cm to spare in every direction.
    feet = MODEL.nominal_feet_m
    for dx in (-0.075, 0.0, 0.075):
        for dz in (-step_m, step_m):
            for extra in ([0.02, 0, 0], [-0.02, 0, 0], [0, 0.02, 0], [0, -0.02, 0],
                          [0, 0, 0.02], [0, 0, -0.02]):
                target = feet + np.array([dx, 0.0, dz]) + extra
                _, ok = MODEL.feet_ik(target)
                assert ok.all(), (step_m, dx, dz, extra)


def test_leg_angles_from_a_joint_state_in_any_order() -> None:
    rng = np.random.default_rng(1)
    values = rng.uniform(-1, 1, 20)
    names = JOINT_NAMES
    perm = rng.permutation(20)
    got = leg_angles_from_joint_state(tuple(names[i] for i in perm), values[perm])
    np.testing.assert_array_equal(got, values[:18].reshape(6, 3))
    with pytest.raises(ValueError, match="lacks LF_coxa"):
        leg_angles_from_joint_state(names[1:], values[1:])
    with pytest.raises(ValueError, match="20 names"):
        leg_angles_from_joint_state(names, values[:5])


def test_wrap_angle() -> None:
    np.testing.assert_allclose(wrap_angle([math.pi, -math.pi, 3 * math.pi / 2, 0.1]),
                               [-math.pi, -math.pi, -math.pi / 2, 0.1])


def test_leg_order_is_leg_names() -> None:
    assert tuple(leg.name for leg in LEGS) == LEG_NAMES
    assert LEGS[0].reach_max_m == pytest.approx(CFG.robot.femur_m + CFG.robot.tibia_m)
    assert 0.0 < LEGS[0].reach_min_m < LEGS[0].reach_max_m


def test_legs_fk_equals_the_stacked_formula_bit_for_bit() -> None:
    """legs_fk writes its three coordinates into one array: the stacked formula's bits."""
    rng = np.random.default_rng(21)
    yaw = np.array([leg.mount_yaw_rad for leg in LEGS])
    coxa, femur, tibia = (np.array([getattr(leg, k) for leg in LEGS])
                          for k in ("coxa_m", "femur_m", "tibia_m"))
    mx, my, mz = (np.array([leg.mount_m[i] for leg in LEGS]) for i in range(3))
    for shape in [(6, 3), (1, 6, 3), (2, 6, 3), (40, 6, 3), (3, 5, 6, 3), (0, 6, 3)]:
        q = rng.normal(0, 2.0, shape)
        q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
        heading = yaw + q1
        radial = coxa + femur * np.cos(q2) + tibia * np.cos(q2 - q3)
        height = femur * np.sin(q2) + tibia * np.sin(q2 - q3)
        want = np.stack([mx + radial * np.cos(heading), my + radial * np.sin(heading),
                         mz + height], -1)
        got = legs_fk(q, LEGS)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert got.tobytes() == want.tobytes(), shape


def test_legs_fk_keeps_a_joint_sample_s_soles_bit_for_bit() -> None:
    """The memo of single samples: the same bits as computed, a fresh copy, never another
    robot's legs."""
    import dataclasses

    from aigtool.robot import kinematics
    from aigtool.robot.kinematics import prepare_legs_fk

    rng = np.random.default_rng(3)
    other = tuple(dataclasses.replace(leg, femur_m=leg.femur_m + 0.01) for leg in LEGS)
    computed: list[int] = []
    formula = kinematics._legs_fk

    def counted(q: np.ndarray, legs: tuple) -> np.ndarray:  # type: ignore[type-arg]
        computed.append(1)
        return formula(q, legs)

    kinematics._legs_fk = counted  # type: ignore[assignment]
    try:
        for trial in range(40):
            q = rng.normal(0, 1.0, (6, 3))
            prepare_legs_fk(q, LEGS)
            n = len(computed)
            got = legs_fk(q[None], LEGS)
            assert len(computed) == n  # taken from the memo
            want = formula(q[None], LEGS)
            assert got.shape == (1, 6, 3) and got.tobytes() == want.tobytes(), trial
            got[:] = 0.0  # the caller's copy: the memo keeps its own
            assert legs_fk(q[None], LEGS).tobytes() == want.tobytes()
            assert legs_fk(q[None], other).tobytes() == formula(q[None], other).tobytes()
            assert legs_fk(q, LEGS).tobytes() == formula(q, LEGS).tobytes()  # (6, 3)
            many = np.stack([q, q])
            assert legs_fk(many, LEGS).tobytes() == formula(many, LEGS).tobytes()
        assert len(kinematics._FK_MEMO) <= kinematics.FK_MEMO_SIZE
    finally:
        kinematics._legs_fk = formula  # type: ignore[assignment]
