"""Pose helpers: analytic rotations, round trips and the rigid-transform algebra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.robot.transforms import (
    compose,
    invert_pose,
    matrix_to_quat_xyzw,
    matrix_to_rpy,
    pose_from_quat,
    pose_from_rpy,
    pose_to_position_quat,
    quat_multiply,
    quat_slerp,
    quat_xyzw_to_matrix,
    quat_xyzw_to_rpy,
    rot_x,
    rot_y,
    rot_z,
    rpy_to_matrix,
    rpy_to_quat_xyzw,
    transform_points,
    transform_vectors,
)

angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.5, 1.5, allow_nan=False)
coord = st.floats(-100.0, 100.0, allow_nan=False)


def test_yaw_turns_x_into_y() -> None:
    r = rpy_to_matrix([0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_positive_pitch_turns_the_nose_down_and_positive_roll_lifts_the_left() -> None:
    p = 0.3
    np.testing.assert_allclose(rpy_to_matrix([0.0, p, 0.0]) @ [1.0, 0.0, 0.0],
                               [math.cos(p), 0.0, -math.sin(p)], atol=1e-15)
    np.testing.assert_allclose(rpy_to_matrix([p, 0.0, 0.0]) @ [0.0, 1.0, 0.0],
                               [0.0, math.cos(p), math.sin(p)], atol=1e-15)


def test_rpy_is_z_y_x_composition() -> None:
    r, p, y = 0.2, -0.4, 1.1
    np.testing.assert_allclose(rpy_to_matrix([r, p, y]), rot_z(y) @ rot_y(p) @ rot_x(r),
                               atol=1e-15)


def test_quaternion_of_a_half_turn_about_z() -> None:
    q = rpy_to_quat_xyzw([0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(q, [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-15)


@pytest.mark.parametrize("axis", [rot_x, rot_y, rot_z])
def test_matrix_to_quat_at_half_turns(axis) -> None:  # type: ignore[no-untyped-def]
    # The trace is -1 here: Shepperd's method must pick a diagonal branch.
    q = matrix_to_quat_xyzw(axis(math.pi))
    np.testing.assert_allclose(quat_xyzw_to_matrix(q), axis(math.pi), atol=1e-15)
    assert q[3] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-15


@settings(max_examples=200, deadline=None)
@given(angle, pitch, angle)
def test_rpy_matrix_round_trip(r: float, p: float, y: float) -> None:
    back = matrix_to_rpy(rpy_to_matrix([r, p, y]))
    np.testing.assert_allclose(rpy_to_matrix(back), rpy_to_matrix([r, p, y]), atol=1e-12)
    assert abs(back[1] - p) < 1e-9


@settings(max_examples=200, deadline=None)
@given(angle, pitch, angle)
def test_quaternion_paths_agree(r: float, p: float, y: float) -> None:
    m = rpy_to_matrix([r, p, y])
    q1 = rpy_to_quat_xyzw([r, p, y])
    q2 = matrix_to_quat_xyzw(m)
    np.testing.assert_allclose(q1, q2, atol=1e-12)
    np.testing.assert_allclose(quat_xyzw_to_matrix(q1), m, atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix(quat_xyzw_to_rpy(q1)), m, atol=1e-12)
    assert q1[3] >= 0.0


def test_gimbal_lock_keeps_the_rotation() -> None:
    m = rpy_to_matrix([0.3, math.pi / 2, 0.5])
    rpy = matrix_to_rpy(m)
    assert rpy[0] == 0.0
    np.testing.assert_allclose(rpy_to_matrix(rpy), m, atol=1e-12)


def test_vectorised_over_leading_dimensions() -> None:
    rng = np.random.default_rng(3)
    rpy = rng.uniform(-1.0, 1.0, (4, 5, 3))
    m = rpy_to_matrix(rpy)
    assert m.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(m[2, 3], rpy_to_matrix(rpy[2, 3]), atol=1e-15)
    assert matrix_to_quat_xyzw(m).shape == (4, 5, 4)


def test_zero_quaternion_raises() -> None:
    with pytest.raises(ValueError, match="zero quaternion"):
        quat_xyzw_to_matrix([0.0, 0.0, 0.0, 0.0])


@settings(max_examples=100, deadline=None)
@given(angle, pitch, angle, angle, pitch, angle)
def test_quaternion_product_is_matrix_product(r1: float, p1: float, y1: float, r2: float,
                                              p2: float, y2: float) -> None:
    a, b = rpy_to_quat_xyzw([r1, p1, y1]), rpy_to_quat_xyzw([r2, p2, y2])
    np.testing.assert_allclose(quat_xyzw_to_matrix(quat_multiply(a, b)),
                               quat_xyzw_to_matrix(a) @ quat_xyzw_to_matrix(b), atol=1e-12)


def test_slerp_halves_a_rotation_about_z() -> None:
    a = rpy_to_quat_xyzw([0.0, 0.0, 0.0])
    b = rpy_to_quat_xyzw([0.0, 0.0, 1.2])
    np.testing.assert_allclose(quat_slerp(a, b, 0.5), rpy_to_quat_xyzw([0.0, 0.0, 0.6]),
                               atol=1e-15)
    np.testing.assert_allclose(quat_slerp(a, b, 0.0), a, atol=1e-15)
    np.testing.assert_allclose(quat_slerp(a, b, 1.0), b, atol=1e-15)
    # The short way: -b is the same rotation.
    np.testing.assert_allclose(quat_slerp(a, -b, 0.5), rpy_to_quat_xyzw([0.0, 0.0, 0.6]),
                               atol=1e-15)
    np.testing.assert_allclose(quat_slerp(a, a, 0.3), a, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(coord, coord, coord, angle, pitch, angle, coord, coord, coord)
def test_pose_algebra(x: float, y: float, z: float, r: float, p: float, yaw: float,
                      px: float, py: float, pz: float) -> None:
    t = pose_from_rpy([x, y, z], [r, p, yaw])
    np.testing.assert_allclose(compose(t, invert_pose(t)), np.eye(4), atol=1e-12)
    pt = np.array([px, py, pz])
    moved = transform_points(t, pt)
    np.testing.assert_allclose(moved, (t @ np.append(pt, 1.0))[:3], atol=1e-10)
    np.testing.assert_allclose(transform_points(invert_pose(t), moved), pt, atol=1e-9)
    np.testing.assert_allclose(transform_vectors(t, pt), t[:3, :3] @ pt, atol=1e-10)
    pos, q = pose_to_position_quat(t)
    np.testing.assert_allclose(pose_from_quat(pos, q), t, atol=1e-12)


def test_compose_chains_frames() -> None:
    # odom <- base_link: 1 m ahead, turned left; base_link <- sensor: 0.3 m ahead.
    t_ob = pose_from_rpy([1.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2])
    t_bs = pose_from_rpy([0.3, 0.0, 0.1], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(compose(t_ob, t_bs)[:3, 3], [1.0, 0.3, 0.1], atol=1e-15)
