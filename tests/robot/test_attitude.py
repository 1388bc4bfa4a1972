"""The accelerometer's tilt estimated while walking (aigtool/robot/attitude.py, docs/robot.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aigtool.config import Config
from aigtool.robot import RobotModel
from aigtool.robot.attitude import TILT_DECIDE_SAMPLES, ImuAttitude, stance_plane_rp
from aigtool.robot.pose import LegOdometry, feet_plane_rp
from aigtool.robot.transforms import rpy_to_matrix

MODEL = RobotModel.from_config(Config().robot)
G = np.array([0.0, 0.0, 9.81])
N_REST, N_WALK = 50, 400


def test_stance_plane_gives_the_feet_plane_of_the_stance_feet() -> None:
    feet = MODEL.nominal_feet_m @ rpy_to_matrix([0.04, -0.03, 0.5])  # level feet, tilted body
    tripod = np.array([True, False, True, False, True, False])
    stance = np.array([[True] * 6, tripod, ~tripod, [True, True] + [False] * 4])
    out = stance_plane_rp(np.repeat(feet[None], 4, 0), stance)
    np.testing.assert_allclose(out[0], feet_plane_rp(feet), atol=1e-12)
    np.testing.assert_allclose(out[1:3], [[0.04, -0.03]] * 2, atol=1e-12)
    assert np.isnan(out[3]).all()  # two feet span no plane


def walk(accel_bias: np.ndarray, true_pitch: np.ndarray, plane: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return times, gyro, accel, rest and plane attitudes of a rest and a walk (no gyro bias)."""
    n = N_REST + N_WALK
    t = np.arange(n, dtype=np.int64) * 20_000_000
    acc = np.stack([rpy_to_matrix([0.0, p, 0.0]).T @ G for p in true_pitch]) + accel_bias
    rest = np.full((n, 2), np.nan)
    rest[:N_REST] = 0.0  # the feet look level at rest
    planes = np.full((n, 2), np.nan)
    planes[N_REST:] = plane
    return t, np.zeros((n, 3)), acc, rest, planes


def test_a_bias_beyond_the_rest_limit_is_found_while_walking_on_level_ground() -> None:
    bias = np.array([0.25, -0.2, 0.0])  # 0.033 rad, beyond rest_tilt_max_rad (0.02)
    rng = np.random.default_rng(3)
    plane = rng.normal(0.0, 0.003, (N_WALK, 2))  # level ground, the feet's scatter
    plane[::5] += 0.1  # a step under the feet now and then
    t, gyro, acc, rest, planes = walk(bias, np.zeros(N_REST + N_WALK), plane)
    att = ImuAttitude(rest_tilt_max_rad=0.02)
    rp = att.update(t, gyro, acc, rest, planes)
    assert att.calibrated == (True, False)
    expect = [math.atan2(bias[1], 9.81), math.atan2(-bias[0], 9.81)]
    np.testing.assert_allclose(att.walking_tilt_offset_rad, expect, atol=0.002)
    assert np.abs(rp[-50:]).max() < 0.003  # the true attitude: level
    assert np.abs(rp[N_REST + TILT_DECIDE_SAMPLES - 5]).max() > 0.02  # before the decision
    # it starts to act once, where the decision falls
    where = np.flatnonzero(~np.isnan(att.relevel_rad[:, 0]))
    assert where.tolist() == [N_REST + TILT_DECIDE_SAMPLES - 1]
    # the same in pieces
    pieces = ImuAttitude(rest_tilt_max_rad=0.02)
    parts, relevel = [], []
    for i in range(0, len(t), 7):
        sl = slice(i, i + 7)
        parts.append(pieces.update(t[sl], gyro[sl], acc[sl], rest[sl], planes[sl]))
        relevel.append(pieces.relevel_rad)
    np.testing.assert_array_equal(np.concatenate(parts), rp)
    np.testing.assert_array_equal(np.concatenate(relevel), att.relevel_rad)


def test_a_sloping_start_is_left_to_the_accelerometer() -> None:
    """The feet stood on a 0.05 rad slope; walking on, the ground under them varies."""
    rng = np.random.default_rng(4)
    true_pitch = np.concatenate([np.full(N_REST, 0.05), rng.uniform(-0.05, 0.05, N_WALK)])
    plane = np.stack([rng.normal(0, 0.003, N_WALK), rng.uniform(-0.05, 0.05, N_WALK)], -1)
    t, gyro, acc, rest, planes = walk(np.zeros(3), true_pitch, plane)
    att = ImuAttitude(rest_tilt_max_rad=0.02)
    rp = att.update(t, gyro, acc, rest, planes)
    assert att.calibrated == (True, False)
    assert np.all(att.walking_tilt_offset_rad == 0.0) and np.isnan(att.relevel_rad).all()
    np.testing.assert_array_equal(rp, ImuAttitude(rest_tilt_max_rad=0.02).update(
        t, gyro, acc, rest))


def test_relevel_turns_the_anchors_about_the_body_and_takes_back_the_tilts_height() -> None:
    odo = LegOdometry()
    feet = np.repeat(MODEL.nominal_feet_m[None], 2, 0)
    stance = np.ones((2, 6), dtype=np.bool_)
    odo.update(feet, stance, np.full((2, 2), np.nan))  # the origin set level
    odo.pose[:2, 3] = (1.0, 0.5)  # walked 1 m ahead and 0.5 m to the left
    before = odo.pose.copy()
    anchors = odo.anchors.copy()
    odo.relevel(np.array([0.02, -0.01]))
    # the height: pitch -0.01 over 1 m ahead, roll 0.02 over 0.5 m to the left
    assert odo.pose[2, 3] - before[2, 3] == pytest.approx(-0.01 * 1.0 - 0.02 * 0.5, abs=1e-15)
    turn = odo.pose[:3, :3] @ before[:3, :3].T
    np.testing.assert_allclose(odo.anchors - [0, 0, odo.pose[2, 3] - before[2, 3]],
                               before[:3, 3] + (anchors - before[:3, 3]) @ turn.T, atol=1e-15)
