"""Sensor models: encoders, foot forces, IMU, laser and IR ranges with noise and outliers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aigtool.config import LEG_NAMES, Config, RangeSensorConfig
from aigtool.robot import RobotModel
from aigtool.robot.head import head_beams
from aigtool.robot.transforms import matrix_to_rpy
from aigtool.sim.gait import GRAVITY_MPS2, GaitParams, WalkPlan, plan_walk
from aigtool.sim.sensors import (
    foot_forces,
    head_scan,
    imu_readings,
    joint_angles,
    quantize,
    range_noise_sigma,
    range_readings,
)
from aigtool.sim.terrain import make_terrain

CFG = Config()
MODEL = RobotModel.from_config(CFG.robot)
SIM = CFG.sim
QUIET = dataclasses.replace(SIM, force_noise_n=0.0, gyro_noise_rps=0.0, gyro_bias_rps=0.0,
                            accel_noise_mps2=0.0, accel_bias_mps2=0.0)
_PLANS: dict[tuple[str, str], WalkPlan] = {}


def plan(terrain: str = "flat", gait: str = "tripod") -> WalkPlan:
    if (terrain, gait) not in _PLANS:
        p = GaitParams(gait, 0.06, 0.12, 0.05, 0.03, 0.5, 1.0)
        _PLANS[terrain, gait] = plan_walk(make_terrain(terrain), MODEL, p, 30.0)
    return _PLANS[terrain, gait]


def test_quantize() -> None:
    np.testing.assert_allclose(quantize(np.array([0.00024, 0.00026, -0.0013]), 0.0005),
                               [0.0, 0.0005, -0.0015])


def test_joint_angles_reproduce_the_feet() -> None:
    p = plan("outdoor")
    tau = np.arange(0.0, 30.0, 0.02)
    body = p.body_state(tau)
    feet, _ = p.feet(tau, body)
    q = joint_angles(p, tau, body, feet)
    back = MODEL.feet_fk(q)
    rel = np.einsum("nji,nkj->nki", body.rotation, feet - body.position_m[:, None, :])
    np.testing.assert_allclose(back, rel, atol=1e-12)


def test_unreachable_feet_raise_naming_the_leg() -> None:
    from aigtool.errors import AigtoolError

    p = plan()
    tau = np.array([5.0])
    body = p.body_state(tau)
    feet, _ = p.feet(tau, body)
    feet = feet.copy()
    feet[0, 2, 2] -= 1.0
    with pytest.raises(AigtoolError, match="leg LR cannot reach its foot at t = 5.000 s"):
        joint_angles(p, tau, body, feet)


@pytest.mark.parametrize(("gait", "share"), [("tripod", 3), ("wave", 5)])
def test_foot_forces_carry_the_weight_in_stance(gait: str, share: int) -> None:
    p = plan("flat", gait)
    tau = np.arange(0.0, 30.0, 0.02)
    body = p.body_state(tau)
    _, stance = p.feet(tau, body)
    f = foot_forces(p, tau, body, stance, SIM, np.random.default_rng(0))
    mag = np.linalg.norm(f, axis=2)
    weight = CFG.robot.mass_kg * GRAVITY_MPS2
    # Mid-walk, a stance foot carries about weight / number of stance feet.
    walking = (tau > 5.0) & (tau < 25.0)
    loaded = stance & (p.load_weights(tau, stance) > 0.99 / share)
    fz = f[..., 2][walking[:, None] & loaded]
    assert fz.mean() == pytest.approx(weight / share, rel=0.02)
    # Swinging feet read only noise (4 N per axis: a rare reading crosses a threshold, which
    # the contact detector's debouncing absorbs, tests/robot/test_contact.py); the thresholds
    # separate nearly all readings.
    foot = CFG.sensors.foot
    assert np.quantile(mag[~stance], 0.95) < foot.release_force_n
    assert np.quantile(mag[~stance], 0.999) < foot.contact_force_n
    assert np.quantile(mag[loaded], 0.001) > foot.contact_force_n
    # At rest all six feet share the weight.
    assert f[tau < 0.9, :, 2].mean() == pytest.approx(weight / 6, rel=0.02)


def test_foot_forces_noise_and_threshold_crossings() -> None:
    p = plan()
    tau = np.arange(0.0, 30.0, 0.02)
    body = p.body_state(tau)
    _, stance = p.feet(tau, body)
    quiet = foot_forces(p, tau, body, stance, QUIET, np.random.default_rng(0))
    noisy = foot_forces(p, tau, body, stance, SIM, np.random.default_rng(0))
    assert np.std(noisy - quiet) == pytest.approx(SIM.force_noise_n, rel=0.05)
    assert np.all(quiet[~stance] == 0.0)
    contact = np.linalg.norm(noisy, axis=2) > CFG.sensors.foot.contact_force_n
    # Contact as the sensors see it agrees with the true stance except within a load ramp.
    assert (contact == stance).mean() > 0.97
    assert not np.any(contact & ~stance)


def test_imu_at_rest_sees_gravity_and_its_bias() -> None:
    p = plan("slope")
    tau = np.arange(0.0, 0.9, 0.02)
    body = p.body_state(tau)
    gyro, acc = imu_readings(body, QUIET, np.random.default_rng(1))
    np.testing.assert_allclose(acc, np.tile([0, 0, GRAVITY_MPS2], (len(tau), 1)), atol=1e-12)
    np.testing.assert_allclose(gyro, 0.0, atol=1e-15)
    g2, a2 = imu_readings(body, SIM, np.random.default_rng(1))
    bias = a2.mean(axis=0) - acc.mean(axis=0)
    assert np.all(np.abs(bias) < 5 * SIM.accel_bias_mps2)
    assert np.std(a2 - a2.mean(axis=0)) == pytest.approx(SIM.accel_noise_mps2, rel=0.2)


def test_imu_on_the_ramp_sees_the_body_pitch() -> None:
    p = plan_walk(make_terrain("slope"), MODEL, GaitParams("tripod", 0.06, 0.12, 0.05, 0.03,
                                                           0.5, 1.0), 60.0)
    tau = np.array([50.0])
    body = p.body_state(tau)
    _, acc = imu_readings(body, QUIET, np.random.default_rng(0))
    pitch = body.rpy_rad[0, 1]
    assert pitch < -0.04
    np.testing.assert_allclose(acc[0], GRAVITY_MPS2 * np.array(
        [-math.sin(pitch), 0.0, math.cos(pitch)]), atol=1e-3)


def test_imu_matches_finite_differences_of_the_true_motion() -> None:
    p = plan("outdoor")
    dt = 0.05
    tau = np.arange(5.0, 25.0, dt)
    body = p.body_state(tau)
    gyro, acc = imu_readings(body, QUIET, np.random.default_rng(0))
    # Angular velocity in base_link: R^T dR/dt.
    r = body.rotation
    dr = np.gradient(r, dt, axis=0)
    omega_hat = np.einsum("nji,njk->nik", r, dr)
    omega = np.stack([omega_hat[:, 2, 1], omega_hat[:, 0, 2], omega_hat[:, 1, 0]], -1)
    np.testing.assert_allclose(gyro[2:-2], omega[2:-2], atol=2e-4)
    # Specific force of the IMU point: R^T (d2p/dt2 + g).
    imu_pos = body.position_m + np.einsum("nij,j->ni", r, np.array(MODEL.imu_mount_m))
    a = np.gradient(np.gradient(imu_pos, dt, axis=0), dt, axis=0)
    spec = np.einsum("nji,nj->ni", r, a + [0, 0, GRAVITY_MPS2])
    np.testing.assert_allclose(acc[4:-4], spec[4:-4], atol=5e-3)
    np.testing.assert_allclose(matrix_to_rpy(r), body.rpy_rad, atol=1e-12)


def test_head_scans_a_line_40_cm_ahead() -> None:
    p = plan()
    tau = np.arange(0.0, 3.0, 0.01)
    pan, tilt = head_scan(tau, p, SIM)
    origin, laser, _ = head_beams(pan, tilt, MODEL.head)
    # Where the beam meets the nominal flat ground (z = -body height in base_link).
    r = (-MODEL.body_height_m - origin[:, 2]) / laser[:, 2]
    hit = origin + r[:, None] * laser
    np.testing.assert_allclose(hit[:, 0], MODEL.head.mount_m[0] + SIM.scan_distance_m,
                               atol=1e-9)
    assert hit[:, 1].max() == pytest.approx(SIM.scan_half_width_m, abs=1e-3)
    assert hit[:, 1].min() == pytest.approx(-SIM.scan_half_width_m, abs=1e-3)
    assert np.all(tilt < 0.0)


def exact_sensor(s: RangeSensorConfig) -> RangeSensorConfig:
    return dataclasses.replace(s, noise_min_m=0.0, noise_max_m=0.0)


def test_laser_without_noise_is_the_exact_distance_to_the_ground() -> None:
    p = plan()
    tau = np.arange(0.0, 10.0, 0.01)
    body = p.body_state(tau)
    pan, tilt = head_scan(tau, p, SIM)
    rd = range_readings(p, body, pan, tilt, "laser", exact_sensor(CFG.sensors.laser), 0.0,
                        np.random.default_rng(0))
    hit = rd.origin_m + rd.range_m[:, None] * rd.direction
    np.testing.assert_allclose(hit[:, 2], 0.0, atol=1e-12)
    np.testing.assert_array_equal(rd.range_m, rd.true_range_m)
    # About 40 cm in front of the head, i.e. 0.3 + 0.4 ahead of the body.
    ahead = hit[:, 0] - body.position_m[:, 0]
    np.testing.assert_allclose(ahead, 0.70, atol=1e-9)


def test_ir_hits_the_ground_close_in_front_within_its_range() -> None:
    p = plan()
    tau = np.arange(0.0, 10.0, 0.1)
    body = p.body_state(tau)
    pan, tilt = head_scan(tau, p, SIM)
    rd = range_readings(p, body, pan, tilt, "ir", exact_sensor(CFG.sensors.ir), 0.0,
                        np.random.default_rng(0))
    assert np.all(rd.range_m > CFG.sensors.ir.min_range_m)
    assert np.all(rd.range_m < CFG.sensors.ir.max_range_m)
    hit = rd.origin_m + rd.range_m[:, None] * rd.direction
    ahead = hit[:, 0] - body.position_m[:, 0]
    assert np.all(ahead > MODEL.nominal_feet_m[0, 0]) and np.all(ahead < 0.70)


def test_range_noise_grows_with_range_within_the_datasheet() -> None:
    s = CFG.sensors.laser
    np.testing.assert_allclose(range_noise_sigma(np.array([0.2, 2.6, 5.0, 7.0]), s),
                               [0.005, 0.0175, 0.03, 0.03])
    p = plan()
    tau = np.arange(0.0, 20.0, 0.01)
    body = p.body_state(tau)
    pan, tilt = head_scan(tau, p, SIM)
    rd = range_readings(p, body, pan, tilt, "laser", s, 0.0, np.random.default_rng(3))
    err = (rd.range_m - rd.true_range_m) / range_noise_sigma(rd.true_range_m, s)
    assert np.std(err) == pytest.approx(1.0, rel=0.05)
    assert abs(np.mean(err)) < 0.05


def test_outliers_are_uniform_within_range() -> None:
    p = plan()
    tau = np.arange(0.0, 20.0, 0.01)
    body = p.body_state(tau)
    pan, tilt = head_scan(tau, p, SIM)
    s = CFG.sensors.laser
    rd = range_readings(p, body, pan, tilt, "laser", s, 0.3, np.random.default_rng(4))
    assert rd.outlier.mean() == pytest.approx(0.3, abs=0.03)
    wrong = rd.range_m[rd.outlier]
    assert wrong.min() >= s.min_range_m and wrong.max() <= s.max_range_m
    assert np.median(wrong) == pytest.approx(0.5 * (s.min_range_m + s.max_range_m), rel=0.1)
    # The other readings are the noisy truth.
    ok = ~rd.outlier
    assert np.abs(rd.range_m[ok] - rd.true_range_m[ok]).max() < 0.05


def test_no_hit_within_range_reads_infinity() -> None:
    p = plan()
    tau = np.arange(0.0, 1.0, 0.01)
    body = p.body_state(tau)
    pan = np.zeros_like(tau)
    tilt = np.full_like(tau, 0.3)  # looking up: nothing to hit
    rd = range_readings(p, body, pan, tilt, "laser", CFG.sensors.laser, 0.0,
                        np.random.default_rng(0))
    assert np.all(np.isinf(rd.range_m)) and np.all(np.isinf(rd.true_range_m))


def test_same_seed_same_readings() -> None:
    p = plan()
    tau = np.arange(0.0, 5.0, 0.02)
    body = p.body_state(tau)
    _, stance = p.feet(tau, body)
    a = foot_forces(p, tau, body, stance, SIM, np.random.default_rng(9))
    b = foot_forces(p, tau, body, stance, SIM, np.random.default_rng(9))
    c = foot_forces(p, tau, body, stance, SIM, np.random.default_rng(10))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (len(tau), len(LEG_NAMES), 3)
