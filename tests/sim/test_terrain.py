"""Terrains: analytic heights, exact ray hits (against brute-force marching), the layouts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.sim.terrain import (
    PARCOURS_STEPS,
    TERRAIN_NAMES,
    Box,
    Cylinder,
    Ellipsoid,
    Plane,
    SineGround,
    make_terrain,
)


def unit(v: list[float]) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return (a / np.linalg.norm(a))[None, :]


def test_names() -> None:
    assert TERRAIN_NAMES == ("parcours", "outdoor", "flat", "slope", "stairs", "blocks")
    with pytest.raises(ValueError, match="unknown terrain 'moon'; expected one of parcours"):
        make_terrain("moon")


def test_flat() -> None:
    t = make_terrain("flat")
    np.testing.assert_array_equal(t.height(np.array([0.0, 5.0]), np.array([-1.0, 3.0])), 0.0)
    assert t.raycast([[1.0, 2.0, 0.7]], [[0.0, 0.0, -1.0]])[0] == pytest.approx(0.7, abs=1e-15)
    assert t.raycast([[1.0, 2.0, 0.7]], [[0.0, 0.0, 1.0]])[0] == math.inf
    # 45 degrees down from 1 m: sqrt(2) m.
    assert t.raycast([[0.0, 0.0, 1.0]], unit([1, 0, -1]))[0] == pytest.approx(math.sqrt(2))


def test_slope_is_flat_then_ten_percent() -> None:
    t = make_terrain("slope")
    np.testing.assert_allclose(t.height(np.array([0.0, 1.5, 2.5, 11.5]), np.zeros(4)),
                               [0.0, 0.0, 0.1, 1.0], atol=1e-15)
    # Straight down at x = 3.5: height 0.2.
    assert t.raycast([[3.5, 0.0, 1.0]], [[0.0, 0.0, -1.0]])[0] == pytest.approx(0.8)


def test_parcours_levels_and_riser_hit() -> None:
    t = make_terrain("parcours")
    for x0, x1, top in PARCOURS_STEPS:
        assert float(t.height(np.array(0.5 * (x0 + x1)), np.array(0.0))) == top
    assert float(t.height(np.array(1.0), np.array(0.0))) == 0.0
    assert float(t.height(np.array(5.3), np.array(0.0))) == 0.0
    # The obstacle under the right legs only.
    assert float(t.height(np.array(5.9), np.array(-0.35))) == 0.12
    assert float(t.height(np.array(5.9), np.array(0.35))) == 0.0
    # A horizontal ray 4 cm above the floor hits the first riser (x = 2.0) face on.
    assert t.raycast([[1.5, 0.0, 0.04]], [[1.0, 0.0, 0.0]])[0] == pytest.approx(0.5)
    # The dead end: walls left, right and ahead.
    assert float(t.height(np.array(7.9), np.array(0.0))) == 0.5
    assert float(t.height(np.array(6.5), np.array(0.85))) == 0.5
    assert float(t.height(np.array(6.5), np.array(-0.85))) == 0.5


def test_parcours_path_crosses_the_steps_in_about_two_minutes() -> None:
    t = make_terrain("parcours")
    xs = t.path_xy_m[:, 0]
    length = float(np.sum(np.hypot(*np.diff(t.path_xy_m, axis=0).T)))
    assert xs.min() < PARCOURS_STEPS[0][0] and xs.max() > PARCOURS_STEPS[-1][1] + 0.6
    assert 100.0 < length / 0.06 < 120.0


def test_layouts_are_fixed() -> None:
    a, b = make_terrain("outdoor"), make_terrain("outdoor")
    assert a.solids == b.solids
    x = np.linspace(-0.5, 4.5, 101)
    np.testing.assert_array_equal(a.height(x, 0.3 * x), b.height(x, 0.3 * x))


def test_outdoor_has_stumps_and_bushes_near_the_path() -> None:
    t = make_terrain("outdoor")
    stumps = [s for s in t.solids if isinstance(s, Cylinder)]
    bushes = [s for s in t.solids if isinstance(s, Ellipsoid)]
    assert len(bushes) >= 4 and len(stumps) >= len(bushes) + 4
    ground = next(s for s in t.solids if isinstance(s, SineGround))
    z = ground.height(*np.meshgrid(np.linspace(0, 4, 50), np.linspace(-1, 1, 50)))
    assert 0.01 < float(z.max() - z.min()) < 0.15


def test_primitives_analytic() -> None:
    o = np.array([[0.0, 0.0, 1.0]])
    down = np.array([[0.0, 0.0, -1.0]])
    cyl = Cylinder(0.0, 0.0, 0.1, 0.3)
    assert cyl.entry(o, down)[0] == pytest.approx(0.7)
    side = cyl.entry(np.array([[-1.0, 0.0, 0.2]]), np.array([[1.0, 0.0, 0.0]]))[0]
    assert side == pytest.approx(0.9)
    assert cyl.entry(np.array([[-1.0, 0.0, 0.4]]), np.array([[1.0, 0.0, 0.0]]))[0] == math.inf
    ell = Ellipsoid(0.0, 0.0, 0.0, 0.2, 0.1)
    assert ell.entry(o, down)[0] == pytest.approx(0.9)
    box = Box(-1.0, 1.0, -1.0, 1.0, 0.25)
    assert box.entry(o, down)[0] == pytest.approx(0.75)
    assert box.entry(np.array([[0.0, 0.0, 0.1]]), down)[0] == 0.0  # origin inside
    plane = Plane(0.0, 0.5, 0.0)
    assert plane.entry(np.array([[0.0, 0.0, 1.0]]), down)[0] == pytest.approx(1.0)
    ground = SineGround(0.0, (0.05,), (2.0,), (0.0,), (0.0,))
    r = ground.entry(np.array([[0.3, 0.0, 1.0]]), down)[0]
    assert r == pytest.approx(1.0 - 0.05 * math.sin(0.6), abs=1e-9)


def brute_force(terrain, o: np.ndarray, d: np.ndarray, max_r: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """First 0.5 mm step along each ray that is at or below the surface."""
    steps = np.arange(0.0, max_r, 0.0005)
    pts = o[:, None, :] + steps[None, :, None] * d[:, None, :]
    below = pts[..., 2] <= terrain.height(pts[..., 0], pts[..., 1])
    first = np.where(below.any(axis=1), np.argmax(below, axis=1), -1)
    return np.where(first >= 0, steps[np.maximum(first, 0)], math.inf)


@pytest.mark.parametrize("name", TERRAIN_NAMES)
def test_raycast_matches_brute_force_marching(name: str) -> None:
    t = make_terrain(name)
    rng = np.random.default_rng(11)
    n = 300
    x0, x1, y0, y1 = t.survey_bounds_m
    o = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n),
                         rng.uniform(0.25, 0.7, n)])
    o[:, 2] += t.height(o[:, 0], o[:, 1]).clip(0.0, None)
    d = np.column_stack([rng.normal(0, 1, n), rng.normal(0, 1, n), -rng.uniform(0.2, 1.5, n)])
    d /= np.linalg.norm(d, axis=1)[:, None]
    exact = t.raycast(o, d, 2.5)
    approx = brute_force(t, o, d, 2.5)
    both = np.isfinite(exact) & np.isfinite(approx)
    assert both.mean() > 0.8
    # The marched hit is the first sample past the exact one.
    assert np.all(approx[both] >= exact[both] - 1e-9)
    assert np.all(approx[both] - exact[both] <= 0.0005 + 1e-9)
    assert np.array_equal(np.isfinite(exact), np.isfinite(approx))


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(TERRAIN_NAMES), st.floats(0.0, 4.0), st.floats(-0.8, 0.8),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.2, 3.0))
def test_hit_point_is_on_the_surface(name: str, x: float, y: float, dx: float, dy: float,
                                     dz: float) -> None:
    t = make_terrain(name)
    o = np.array([[x, y, float(t.height(np.array(x), np.array(y))) + 0.6]])
    d = unit([dx, dy, -dz])
    r = float(t.raycast(o, d, 10.0)[0])
    assert math.isfinite(r)
    before = o[0] + (r - 1e-6) * d[0]
    after = o[0] + (r + 1e-6) * d[0]
    assert before[2] > float(t.height(before[:1], before[1:2])[0]) - 1e-7
    assert after[2] <= float(t.height(after[:1], after[1:2])[0]) + 1e-7


@pytest.mark.parametrize("name", ["stairs", "blocks"])
def test_the_step_courses_make_most_steps_not_level(name: str) -> None:
    from aigtool.config import load_config
    from aigtool.robot import RobotModel
    from aigtool.sim.gait import GaitParams, plan_walk

    cfg = load_config(None)
    s = cfg.sim
    params = GaitParams(gait="tripod", speed_mps=s.speed_mps, stride_m=s.stride_m,
                        swing_clearance_m=s.swing_clearance_m, odometry_error=0.03,
                        body_tilt_gain=s.body_tilt_gain, rest_s=s.rest_s)
    t = make_terrain(name)
    plan = plan_walk(t, RobotModel.from_config(cfg.robot), params, 110.0)
    k = np.linspace(-0.025, 0.025, 5)
    changed = total = 0
    for td, lo in zip(plan.td_xyz_m, plan.lo_xyz_m, strict=True):
        for a, b in zip(lo, td[1:], strict=True):
            around = t.height(b[0] + k[:, None], b[1] + k[None, :])
            changed += abs(b[2] - a[2]) > 0.03 or float(np.ptp(around)) > 0.03
            total += 1
    assert total > 300 and changed / total >= 0.4, (changed, total)
