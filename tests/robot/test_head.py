"""Head kinematics: analytic beams, the aiming inverse, beam frames."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.robot.head import beam_frame, head_aim, head_beams, head_geometry

HEAD = head_geometry(Config().robot.head)
MOUNT = np.array(HEAD.mount_m)


def test_straight_ahead() -> None:
    origin, laser, ir = head_beams(0.0, 0.0, HEAD)
    np.testing.assert_allclose(origin, MOUNT + [HEAD.tilt_offset_m + HEAD.sensor_offset_m, 0, 0],
                               atol=1e-15)
    np.testing.assert_allclose(laser, [1.0, 0.0, 0.0], atol=1e-15)
    off = HEAD.ir_tilt_offset_rad
    np.testing.assert_allclose(ir, [math.cos(off), 0.0, math.sin(off)], atol=1e-15)


def test_pan_left_and_look_down() -> None:
    _, laser, _ = head_beams(math.pi / 2, 0.0, HEAD)
    np.testing.assert_allclose(laser, [0.0, 1.0, 0.0], atol=1e-15)
    origin, laser, _ = head_beams(0.0, -math.pi / 2, HEAD)
    np.testing.assert_allclose(laser, [0.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(origin, MOUNT + [HEAD.tilt_offset_m, 0.0, -HEAD.sensor_offset_m],
                               atol=1e-15)


def test_ir_looks_further_down_than_the_laser() -> None:
    _, laser, ir = head_beams(0.4, -0.5, HEAD)
    assert ir[2] < laser[2]
    assert math.isclose(float(laser @ ir), math.cos(HEAD.ir_tilt_offset_rad), abs_tol=1e-12)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.15, 0.45), st.floats(0.05, 5.0))
def test_aim_inverts_the_beam(pan: float, tilt: float, r: float) -> None:
    origin, laser, _ = head_beams(pan, tilt, HEAD)
    target = origin + r * laser
    p, t, ok = head_aim(target, HEAD)
    assert bool(ok)
    assert abs(float(p) - pan) < 1e-9 and abs(float(t) - tilt) < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(0.9, 3.0), st.floats(-1.0, 1.0), st.floats(-0.6, 0.2))
def test_aimed_beam_passes_through_the_target(x: float, y: float, z: float) -> None:
    target = np.array([x, y, z])
    pan, tilt, ok = head_aim(target, HEAD)
    assert bool(ok)
    origin, laser, _ = head_beams(pan, tilt, HEAD)
    to_target = target - origin
    dist = float(np.linalg.norm(to_target))
    np.testing.assert_allclose(to_target / dist, laser, atol=1e-12)


def test_aim_behind_the_robot_is_infeasible() -> None:
    _, _, ok = head_aim(np.array([[-1.0, 0.0, 0.0], [MOUNT[0] + 0.01, 0.0, MOUNT[2]]]), HEAD)
    assert not ok.any()


def test_beam_frame_is_a_right_handed_frame_along_the_beam() -> None:
    pans = np.array([-0.7, 0.0, 0.9])
    tilts = np.array([-0.6, 0.1, -1.0])
    for sensor in ("laser", "ir"):
        t = beam_frame(pans, tilts, HEAD, sensor)
        r = t[:, :3, :3]
        np.testing.assert_allclose(np.einsum("nji,njk->nik", r, r), np.tile(np.eye(3), (3, 1, 1)),
                                   atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
        origin, laser, ir = head_beams(pans, tilts, HEAD)
        np.testing.assert_allclose(r[:, :, 0], laser if sensor == "laser" else ir, atol=1e-12)
        np.testing.assert_allclose(t[:, :3, 3], origin, atol=1e-15)


def test_head_beams_equal_the_stacked_formulas_bit_for_bit() -> None:
    """head_beams and head_beam write their coordinates into one array: np.stack's bits."""
    from aigtool.config import Config
    from aigtool.robot import RobotModel
    from aigtool.robot.head import head_beam, head_beams

    head = RobotModel.from_config(Config().robot).head
    rng = np.random.default_rng(8)

    def elevation(pan: np.ndarray, tilt: np.ndarray) -> np.ndarray:
        return np.stack([np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan),
                         np.sin(tilt)], -1)

    for shape in [(), (1,), (2,), (9,), (3, 4), (0,)]:
        pan, tilt = rng.normal(0, 1.5, shape), rng.normal(0, 1.0, shape)
        laser = elevation(pan, tilt)
        ir = elevation(pan, tilt + head.ir_tilt_offset_rad)
        swing = np.stack([np.cos(pan), np.sin(pan), np.zeros_like(pan)], -1)
        origin = (np.asarray(head.mount_m) + head.tilt_offset_m * swing
                  + head.sensor_offset_m * laser)
        for got, want in zip(head_beams(pan, tilt, head), (origin, laser, ir), strict=True):
            assert got.shape == want.shape and got.tobytes() == want.tobytes(), shape
        o, beam, none = head_beam(pan, tilt, head, "laser")
        assert none is None and o.tobytes() == origin.tobytes()
        assert beam.tobytes() == laser.tobytes()
