"""The walk: speed profile, terrain-following body, gait timing, footholds, slip, swings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aigtool.config import LEG_NAMES, Config
from aigtool.errors import AigtoolError
from aigtool.robot import RobotModel
from aigtool.sim.gait import GAITS, GaitParams, SpeedProfile, WalkPlan, plan_walk
from aigtool.sim.terrain import make_terrain

MODEL = RobotModel.from_config(Config().robot)


def params(gait: str = "tripod", e: float = 0.03, speed: float = 0.06) -> GaitParams:
    return GaitParams(gait=gait, speed_mps=speed, stride_m=0.12, swing_clearance_m=0.05,
                      odometry_error=e, body_tilt_gain=0.5, rest_s=1.0)


_PLANS: dict[tuple[str, str, float, float], WalkPlan] = {}


def plan(terrain: str = "flat", gait: str = "tripod", e: float = 0.03,
         duration: float = 30.0) -> WalkPlan:
    key = (terrain, gait, e, duration)
    if key not in _PLANS:
        _PLANS[key] = plan_walk(make_terrain(terrain), MODEL, params(gait, e), duration)
    return _PLANS[key]


def test_speed_profile_is_continuous_and_bounded() -> None:
    prof = SpeedProfile(0.06, 1.0, 2.0, 10.0)
    t = np.linspace(0.0, 20.0, 20001)
    s, v, a = prof.evaluate(t)
    assert np.all(np.diff(s) >= 0.0)
    assert v.max() == pytest.approx(0.06) and v.min() == 0.0
    assert s[-1] == pytest.approx(prof.distance_m) == pytest.approx(0.06 * 12.0)
    # Speed is the derivative of s, acceleration that of speed.
    np.testing.assert_allclose(np.gradient(s, t), v, atol=1e-6)
    np.testing.assert_allclose(np.gradient(v, t)[1:-1], a[1:-1], atol=1e-3)
    assert np.all(v[t <= 1.0] == 0.0) and np.all(v[t >= prof.walk_end_s] == 0.0)
    q = np.array([0.0, 1e-4, 0.03, 0.5, 0.72])
    s_back, _, _ = prof.evaluate(prof.time_at(q))
    np.testing.assert_allclose(s_back, q, atol=1e-9)


def test_walk_length_and_whole_swings() -> None:
    p = plan("parcours", duration=120.0)
    # The parcours path is 6.5 m; the walk stops short of it at a whole number of half cycles.
    assert 6.3 < p.profile.distance_m <= 6.5
    assert p.phase_end == pytest.approx(round(p.phase_end / 0.5) * 0.5, abs=1e-12)
    assert p.profile.walk_end_s < 120.0 - 1.0
    short = plan("flat", duration=30.0)
    assert short.profile.distance_m == pytest.approx(0.06 * (30.0 - 2.0 - 2.0), abs=0.06)


def test_body_follows_the_terrain() -> None:
    flat = plan("flat")
    tau = np.linspace(0.0, 30.0, 601)
    b = flat.body_state(tau)
    np.testing.assert_allclose(b.position_m[:, 2], MODEL.body_height_m, atol=1e-12)
    np.testing.assert_allclose(b.rpy_rad, 0.0, atol=1e-12)
    slope = plan("slope", duration=60.0)
    b = slope.body_state(np.array([50.0]))
    x = b.position_m[0, 0]
    assert x > 2.5  # on the ramp, well past its foot
    assert b.position_m[0, 2] == pytest.approx(0.1 * (x - 1.5) + MODEL.body_height_m, abs=1e-3)
    assert b.rpy_rad[0, 1] == pytest.approx(-math.atan(0.5 * 0.1), abs=1e-4)
    par = plan("parcours", duration=120.0)
    s = np.linspace(0.0, par.profile.distance_m, 200)
    z = par.body.state(s, np.zeros_like(s), np.zeros_like(s)).position_m[:, 2]
    assert z.max() == pytest.approx(0.15 + MODEL.body_height_m, abs=0.01)


def test_body_state_derivatives_are_consistent() -> None:
    p = plan("outdoor", duration=60.0)
    tau = np.arange(5.0, 40.0, 0.05)
    b = p.body_state(tau)
    # The tables are piecewise linear on 5 mm: compare over steps longer than that.
    np.testing.assert_allclose(np.gradient(b.position_m, tau, axis=0)[1:-1],
                               b.velocity_mps[1:-1], atol=2e-5)
    np.testing.assert_allclose(np.gradient(b.velocity_mps, tau, axis=0)[5:-5],
                               b.acceleration_mps2[5:-5], atol=2e-4)


def stance_segments(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


@pytest.mark.parametrize("gait", ["tripod", "wave"])
def test_gait_coordination(gait: str) -> None:
    p = plan("flat", gait)
    tau = np.arange(0.0, 30.0, 0.005)
    _, stance = p.feet(tau)
    swinging = (~stance).sum(axis=1)
    assert swinging.max() == (3 if gait == "tripod" else 1)
    # Standing at the start and the end: all feet down.
    assert stance[tau <= 1.0].all() and stance[tau >= p.profile.walk_end_s].all()
    if gait == "tripod":
        groups = [[LEG_NAMES.index(n) for n in ("LF", "RM", "LR")],
                  [LEG_NAMES.index(n) for n in ("RF", "LM", "RR")]]
        for g in groups:
            assert np.all(stance[:, g] == stance[:, g[:1]])
    share, offsets = GAITS[gait]
    assert share == (0.5 if gait == "tripod" else 1 / 6)
    assert sorted(offsets) == sorted(LEG_NAMES)


def test_footholds_are_on_the_surface() -> None:
    for name in ("parcours", "outdoor", "slope"):
        p = plan(name, duration=60.0)
        for xyz in p.td_xyz_m:
            np.testing.assert_allclose(xyz[:, 2], p.terrain.height(xyz[:, 0], xyz[:, 1]),
                                       atol=1e-12)


def test_parcours_walk_steps_on_every_level() -> None:
    p = plan("parcours", duration=120.0)
    tz = np.concatenate(p.td_xyz_m)[:, 2]
    for level in (0.0, 0.05, 0.08, 0.15, 0.12):
        assert np.any(np.isclose(tz, level)), level
    # Only the right feet climb the side obstacle (paper IV).
    right = np.concatenate([p.td_xyz_m[LEG_NAMES.index(n)] for n in ("RF", "RM", "RR")])
    left = np.concatenate([p.td_xyz_m[LEG_NAMES.index(n)] for n in ("LF", "LM", "LR")])
    assert np.any(np.isclose(right[:, 2], 0.12)) and not np.any(np.isclose(left[:, 2], 0.12))


def test_steps_are_stride_long_and_the_first_group_swings_first() -> None:
    p = plan("flat", e=0.0)
    lf = p.td_xyz_m[LEG_NAMES.index("LF")]
    steps = np.diff(lf[:, 0])
    # Steady state: one stride per cycle; the first swing is a half step.
    np.testing.assert_allclose(steps[2:-2], 0.12, atol=1e-9)
    assert steps[0] == pytest.approx(0.06 + 0.06, abs=1e-9)
    assert p.lo_time_s[LEG_NAMES.index("LF")][0] == pytest.approx(1.0)
    assert p.lo_time_s[LEG_NAMES.index("RF")][0] > p.td_time_s[LEG_NAMES.index("LF")][1] - 1e-9


@pytest.mark.parametrize("e", [0.0, 0.03, 0.10])
def test_stance_feet_slide_by_the_odometric_error(e: float) -> None:
    p = plan("flat", e=e)
    tau = np.arange(0.0, 30.0, 0.02)
    body = p.body_state(tau)
    feet, stance = p.feet(tau, body)
    rel = feet - body.position_m[:, None, :]
    feet_body = np.einsum("nji,nkj->nki", body.rotation, rel)
    for leg in range(6):
        for a, b in stance_segments(stance[:, leg]):
            if b - a < 10:
                continue
            world = feet[b, leg] - feet[a, leg]
            travel = body.position_m[b] - body.position_m[a]
            stroke = feet_body[a, leg] - feet_body[b, leg]
            # In the world the foot slides back by e / (1 - e) of the body's travel ...
            np.testing.assert_allclose(world[:2], -e / (1 - e) * travel[:2], atol=1e-12)
            # ... so the encoders see a stroke 1 / (1 - e) times the true travel.
            assert stroke[0] * (1 - e) == pytest.approx(travel[0], abs=1e-9)


def test_swing_feet_clear_the_terrain() -> None:
    for name in ("parcours", "outdoor"):
        p = plan(name, duration=120.0 if name == "parcours" else 60.0)
        tau = np.arange(0.0, p.profile.walk_end_s, 0.004)
        feet, stance = p.feet(tau)
        ground = p.terrain.height(feet[..., 0], feet[..., 1])
        gap = feet[..., 2] - ground
        assert gap[stance].min() > -1e-9 and abs(gap[stance]).max() < 1e-9
        assert gap[~stance].min() > -1e-9
        # The apex clears both ends of the swing (and all ground between) by the clearance.
        for lo, td, top in zip(p.lo_xyz_m, p.td_xyz_m, p.swing_top_m, strict=True):
            assert np.all(top >= np.maximum(lo[:, 2], td[1:, 2]) + 0.05 - 1e-12)
        mid = ~stance & (gap > 0.05 - 1e-9)
        assert mid.sum() > 0.3 * (~stance).sum()


def test_stance_changes_are_continuous() -> None:
    p = plan("parcours", duration=120.0)
    tau = np.arange(0.0, 120.0, 0.001)
    feet, _ = p.feet(tau)
    # 1 ms apart, a foot never jumps: continuity across lift-off and touch-down.
    assert np.abs(np.diff(feet, axis=0)).max() < 0.002


def test_load_weights() -> None:
    p = plan("flat")
    tau = np.arange(0.0, 30.0, 0.02)
    _, stance = p.feet(tau)
    w = p.load_weights(tau, stance)
    assert np.all(w[~stance] == 0.0)
    assert w.sum(axis=1).max() <= 1.0 + 1e-12
    np.testing.assert_allclose(w[tau < 0.9], 1.0 / 6.0)
    mid = (tau > 10.0) & (tau < 20.0)
    full = np.isclose(w[mid][stance[mid]], 1.0 / 3.0)
    assert full.mean() > 0.8  # most of a tripod stance carries a third of the weight


def test_bad_parameters() -> None:
    t = make_terrain("flat")
    with pytest.raises(AigtoolError, match="speed 0.5 m/s is outside"):
        plan_walk(t, MODEL, params(speed=0.5), 10.0)
    with pytest.raises(AigtoolError, match="unknown gait 'hop'"):
        plan_walk(t, MODEL, params(gait="hop"), 10.0)


def test_too_short_to_walk_stands_still() -> None:
    p = plan_walk(make_terrain("flat"), MODEL, params(), 1.5)
    assert p.profile.distance_m == 0.0
    _, stance = p.feet(np.linspace(0.0, 1.5, 50))
    assert stance.all()
