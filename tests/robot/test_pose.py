"""Pose estimation: leg odometry, IMU attitude and the transform tree on analytic motions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.robot import RobotModel
from aigtool.robot.pose import ImuAttitude, LegOdometry, RestDetector, feet_plane_rp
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


def test_exchange_of_tripods_does_not_follow_the_feet_that_already_lift() -> None:
    """At an instantaneous exchange the force flags lag: the feet that carried the body are
    already swinging (here 2 mm up and 1 mm ahead) when the new tripod first reads loaded.
    The body moves on at its pace, so neither the pose nor the new anchors take the swing in."""
    tripod_a = np.array([True, False, True, False, True, False])
    world = MODEL.nominal_feet_m.copy()
    world[:, 2] -= MODEL.nominal_feet_m[:, 2].min()
    body = np.array([0.0, 0.0, -MODEL.nominal_feet_m[:, 2].min()])
    feet_b, stance, truth = [], [], []
    step, half = 0.004, 25
    for k in range(300):
        phase_a = (k // half) % 2 == 0
        st_flags = tripod_a if phase_a else ~tripod_a
        body = body + np.array([step, 0.0, 0.0])
        seen = world.copy()
        if k % half == 0 and k > 0:
            seen[~st_flags] += [0.001, 0.0, 0.002]  # just lifted, flags already switched
        elif k > 0:
            world[~st_flags, 0] += 2 * step
            seen = world.copy()
        feet_b.append(seen - body)
        stance.append(st_flags)
        truth.append(body.copy())
    out = LegOdometry().update(np.array(feet_b), np.array(stance), np.zeros((300, 2)))
    est = out[:, :3, 3] - out[0, :3, 3]
    np.testing.assert_allclose(est, np.array(truth) - truth[0], atol=1e-9)


def imu_at_rest(n: int, rpy: list[float], gyro_bias: np.ndarray, accel_bias: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(n, dtype=np.int64) * 20_000_000
    acc = rpy_to_matrix(rpy).T @ np.array([0.0, 0.0, 9.81]) + accel_bias
    return t, np.repeat(gyro_bias[None], n, 0), np.repeat(acc[None], n, 0)


def test_rest_on_level_ground_calibrates_gyro_and_accelerometer() -> None:
    roll, pitch = 0.03, -0.02
    gb, ab = np.array([0.004, -0.009, 0.02]), np.array([0.05, -0.07, 0.02])
    t, gyro, acc = imu_at_rest(300, [roll, pitch, 0.4], gb, ab)
    rest = np.full((300, 2), np.nan)
    rest[:50] = (roll, pitch)  # 0.98 s standing still, the feet's attitude on level ground
    att = ImuAttitude()
    rp = att.update(t, gyro, acc, rest)
    assert att.calibrated == (True, True)
    np.testing.assert_allclose(att.gyro_bias_rps, gb, atol=1e-12)
    # only the part across gravity is observable, and that is what is removed
    up = rpy_to_matrix([roll, pitch, 0.0]).T @ np.array([0.0, 0.0, 1.0])
    across = ab - (ab @ up) * up
    np.testing.assert_allclose(att.accel_bias_mps2 - (att.accel_bias_mps2 @ up) * up, across,
                               atol=1e-6)
    np.testing.assert_allclose(rp[50:], np.repeat([[roll, pitch]], 250, 0), atol=1e-6)
    # without the calibration the biases tilt the attitude
    plain = ImuAttitude().update(t, gyro, acc)
    assert np.abs(plain[-1] - [roll, pitch]).max() > 0.005


def test_rest_on_sloping_ground_calibrates_the_gyro_only() -> None:
    gb = np.array([0.004, -0.009, 0.02])
    t, gyro, acc = imu_at_rest(600, [0.0, 0.08, 0.0], gb, np.zeros(3))
    rest = np.full((600, 2), np.nan)
    rest[:50] = (0.0, 0.0)  # the feet stand on a 0.08 rad slope: they look level to the body
    att = ImuAttitude(rest_tilt_max_rad=0.02)
    rp = att.update(t, gyro, acc, rest)
    assert att.calibrated == (True, False)
    np.testing.assert_allclose(att.gyro_bias_rps, gb, atol=1e-12)
    assert np.all(att.accel_bias_mps2 == 0.0)
    # the attitude settles on the accelerometer's, now free of the gyro's pull
    np.testing.assert_allclose(rp[-1], [0.0, 0.08], atol=1e-6)


def test_a_short_rest_calibrates_nothing() -> None:
    t, gyro, acc = imu_at_rest(100, [0.0, 0.0, 0.0], np.array([0.01, 0, 0]), np.zeros(3))
    rest = np.full((100, 2), np.nan)
    rest[:10] = (0.0, 0.0)  # 0.18 s
    att = ImuAttitude()
    rp = att.update(t, gyro, acc, rest)
    assert att.calibrated == (False, False) and np.all(att.gyro_bias_rps == 0.0)
    np.testing.assert_array_equal(rp, ImuAttitude().update(t, gyro, acc))


def test_rest_calibration_chunked_equals_one_call() -> None:
    t, gyro, acc = imu_at_rest(120, [0.01, 0.02, 0.0], np.array([0.003, 0.002, 0.0]),
                               np.array([0.04, 0.03, 0.0]))
    rest = np.full((120, 2), np.nan)
    rest[:40] = (0.01, 0.02)
    one = ImuAttitude().update(t, gyro, acc, rest)
    att = ImuAttitude()
    parts = [att.update(t[i:i + 7], gyro[i:i + 7], acc[i:i + 7], rest[i:i + 7])
             for i in range(0, 120, 7)]
    np.testing.assert_array_equal(np.concatenate(parts), one)


def test_feet_plane_gives_the_attitude_on_level_ground() -> None:
    rot = rpy_to_matrix([0.05, -0.08, 0.7])
    feet_b = MODEL.nominal_feet_m @ rot  # level world feet seen from the tilted body (R^T p)
    roll, pitch = feet_plane_rp(feet_b)
    assert roll == pytest.approx(0.05, abs=1e-12) and pitch == pytest.approx(-0.08, abs=1e-12)
    assert math.isnan(feet_plane_rp(feet_b[:2])[0])


def test_rest_is_the_still_stand_at_the_start_only() -> None:
    n = 40
    feet = np.repeat(MODEL.nominal_feet_m[None], n, 0)
    stance = np.ones((n, 6), bool)
    stance[0] = False            # no force reading yet
    stance[20:25, ::2] = False   # a tripod lifts
    det = RestDetector()
    rest = det.update(feet[:10], stance[:10])
    rest = np.concatenate([rest, det.update(feet[10:], stance[10:])])
    at_rest = ~np.isnan(rest[:, 0])
    assert at_rest.tolist() == [False] + [True] * 19 + [False] * 20  # not again at 25-39
    np.testing.assert_allclose(rest[1], feet_plane_rp(MODEL.nominal_feet_m), atol=1e-15)
    # a log that starts walking has no rest
    walking = RestDetector().update(feet, np.tile([True, False] * 3, (n, 1)))
    assert np.isnan(walking).all()
    # nor has one whose feet move before they are all loaded
    moved = feet.copy()
    moved[1:] += [0.01, 0.0, 0.0]
    st2 = stance.copy()
    st2[1] = False
    assert np.isnan(RestDetector().update(moved, st2)).all()
