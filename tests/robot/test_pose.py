"""Pose estimation: leg odometry, IMU attitude and the transform tree on analytic motions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.robot import RobotModel
from aigtool.robot.pose import ImuAttitude, LegOdometry
from aigtool.robot.tf import TfTree
from aigtool.robot.transforms import pose_from_rpy, rpy_to_matrix, rpy_to_quat_xyzw

MODEL = RobotModel.from_config(Config().robot)


def body_frame_feet(world_feet: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Feet fixed in the world seen from a body at `pose` (odom <- base_link)."""
    inv_r = pose[:3, :3].T
    return (world_feet - pose[:3, 3]) @ inv_r.T


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.5, 0.5),
       st.floats(-0.08, 0.08), st.floats(-0.08, 0.08))
def test_stance_feet_fixed_give_the_body_motion(dx: float, dy: float, dyaw: float,
                                                roll: float, pitch: float) -> None:
    start = pose_from_rpy([0.0, 0.0, 0.2], [roll, pitch, 0.0])
    world_feet = MODEL.nominal_feet_m @ start[:3, :3].T + start[:3, 3]
    steps = 10
    feet, rp, truth = [], [], []
    for k in range(steps + 1):
        f = k / steps
        pose = pose_from_rpy([dx * f, dy * f, 0.2], [roll, pitch, dyaw * f])
        truth.append(pose)
        feet.append(body_frame_feet(world_feet, pose))
        rp.append([roll, pitch])
    odo = LegOdometry()
    out = odo.update(np.array(feet), np.ones((steps + 1, 6), bool), np.array(rp))
    # the world starts at the body: x = y = yaw = 0, lowest foot at z = 0
    rel = np.linalg.inv(truth[0]) @ truth[-1]
    rel_est = np.linalg.inv(out[0]) @ out[-1]
    np.testing.assert_allclose(rel_est[:3, 3], rel[:3, 3], atol=1e-9)
    np.testing.assert_allclose(rel_est[:3, :3], rel[:3, :3], atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.5, 0.5),
       st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))
def test_without_imu_the_feet_give_the_full_rotation(dx: float, dy: float, dyaw: float,
                                                      roll: float, pitch: float) -> None:
    start = pose_from_rpy([0.0, 0.0, 0.2], [0.0, 0.0, 0.0])
    world_feet = MODEL.nominal_feet_m @ start[:3, :3].T + start[:3, 3]
    feet, truth = [], []
    for k in range(11):
        f = k / 10
        pose = pose_from_rpy([dx * f, dy * f, 0.2], [roll * f, pitch * f, dyaw * f])
        truth.append(pose)
        feet.append(body_frame_feet(world_feet, pose))
    out = LegOdometry().update(np.array(feet), np.ones((11, 6), bool), np.full((11, 2), np.nan))
    rel = np.linalg.inv(truth[0]) @ truth[-1]
    rel_est = np.linalg.inv(out[0]) @ out[-1]
    np.testing.assert_allclose(rel_est, rel, atol=1e-9)


def test_world_origin_puts_the_lowest_stance_foot_on_z0() -> None:
    odo = LegOdometry()
    out = odo.update(MODEL.nominal_feet_m[None], np.ones((1, 6), bool), np.zeros((1, 2)))
    feet_w = MODEL.nominal_feet_m @ out[0, :3, :3].T + out[0, :3, 3]
    assert feet_w[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    assert out[0, 0, 3] == 0.0 and out[0, 1, 3] == 0.0


@pytest.mark.parametrize("double_support", [True, False])
def test_tripod_walk_with_swing_legs_tracks_the_body(double_support: bool) -> None:
    """Alternating tripods; a swing foot's anchor is renewed at touch-down.

    With double support both tripods stand for one sample at each exchange; without it the
    exchange is instantaneous and the feet that just lifted (they have not moved yet) carry
    the pose for that sample.
    """
    tripod_a = np.array([True, False, True, False, True, False])  # LF, LR, RM
    world = MODEL.nominal_feet_m.copy()
    world[:, 2] -= MODEL.nominal_feet_m[:, 2].min()
    body = np.array([0.0, 0.0, -MODEL.nominal_feet_m[:, 2].min()])
    odo = LegOdometry()
    feet_b, stance, truth = [], [], []
    step = 0.004
    half = 25
    for k in range(200):
        phase_a = (k // half) % 2 == 0
        st_flags = tripod_a if phase_a else ~tripod_a
        first = k % half == 0 and k > 0
        if first and double_support:
            st_flags = np.ones(6, bool)
        else:
            body = body + np.array([step, 0.0, 0.0])
            if not first:
                # swing feet move forward twice the body step (they start the sample after)
                world[~st_flags, 0] += 2 * step
        feet_b.append(world - body)
        stance.append(st_flags)
        truth.append(body.copy())
    out = odo.update(np.array(feet_b), np.array(stance), np.zeros((200, 2)))
    est = out[:, :3, 3] - out[0, :3, 3]
    tru = np.array(truth) - truth[0]
    np.testing.assert_allclose(est, tru, atol=1e-9)


def test_chunked_update_equals_one_call() -> None:
    rng = np.random.default_rng(3)
    feet = MODEL.nominal_feet_m[None] + rng.normal(0, 0.01, (50, 6, 3))
    stance = rng.random((50, 6)) < 0.7
    rp = rng.normal(0, 0.02, (50, 2))
    one = LegOdometry().update(feet, stance, rp)
    odo = LegOdometry()
    parts = [odo.update(feet[i:i + 7], stance[i:i + 7], rp[i:i + 7]) for i in range(0, 50, 7)]
    np.testing.assert_array_equal(np.concatenate(parts), one)


def test_imu_attitude_from_gravity() -> None:
    roll, pitch = 0.1, -0.2
    g_world = np.array([0.0, 0.0, 9.81])
    acc = rpy_to_matrix([roll, pitch, 0.3]).T @ g_world  # specific force seen in the body
    att = ImuAttitude()
    t = np.arange(100, dtype=np.int64) * 20_000_000
    rp = att.update(t, np.zeros((100, 3)), np.repeat(acc[None], 100, 0))
    np.testing.assert_allclose(rp[-1], [roll, pitch], atol=1e-9)


def test_imu_attitude_smooths_a_jolt() -> None:
    att = ImuAttitude()
    t = np.arange(3, dtype=np.int64) * 20_000_000
    acc = np.array([[0, 0, 9.81], [5.0, 0, 9.81], [0, 0, 9.81]])
    rp = att.update(t, np.zeros((3, 3)), acc)
    jolt_pitch = math.atan2(-5.0, 9.81)
    assert abs(rp[1, 1]) < 0.1 * abs(jolt_pitch)


def test_tf_tree_lookups() -> None:
    tf = TfTree()
    tf.set("base_link", "head_base", np.array([0.3, 0, 0.06]), np.array([0, 0, 0, 1.0]), True)
    q = rpy_to_quat_xyzw([0.0, 0.0, math.pi / 2])
    tf.set("/head_base", "/scanner", np.array([0.1, 0, 0]), q, True)
    m = tf.lookup("base_link", "scanner")
    assert m is not None
    np.testing.assert_allclose(m[:3, 3], [0.4, 0, 0.06])
    np.testing.assert_allclose(m[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    back = tf.lookup("scanner", "base_link")
    assert back is not None
    np.testing.assert_allclose(back @ m, np.eye(4), atol=1e-12)
    assert tf.lookup("base_link", "nowhere") is None
    assert np.array_equal(tf.lookup("x", "x"), np.eye(4))
