"""Eq. 4-6 on hand-made foot maps: exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from aigtool.footholds import FootMap, choose, decide, distance_weights, map_credibility


def test_eq4_mean_below_median() -> None:
    # mean 0.4, median 0.5
    assert map_credibility([0.0, 0.5, 0.5, 0.6, 0.4]) == pytest.approx(0.4)


def test_eq4_median_below_mean() -> None:
    # one very credible cell lifts the mean (0.28) above the median (0.1)
    assert map_credibility([0.1, 0.1, 0.1, 0.1, 1.0]) == pytest.approx(0.1)


def test_eq4_undefined_cells_are_left_out() -> None:
    cred = np.array([[0.8, np.nan], [np.nan, 0.6]])
    # the two defined cells: mean 0.7, median 0.7
    assert map_credibility(cred) == pytest.approx(0.7)
    # the same through a mask (a foot map stores 0 where undefined)
    assert map_credibility(np.nan_to_num(cred), np.isfinite(cred)) == pytest.approx(0.7)
    assert map_credibility(np.full((3, 3), np.nan)) == 0.0


def test_eq4_too_few_defined_cells_give_zero() -> None:
    cred = np.full((7, 7), np.nan)
    cred.ravel()[:12] = 0.9  # 12 of 49 < a quarter
    assert map_credibility(cred) == 0.0
    cred.ravel()[12] = 0.9   # 13 of 49 >= a quarter
    assert map_credibility(cred) == pytest.approx(0.9)


@given(arrays(np.float64, st.integers(1, 49), elements=st.floats(0.0, 1.0)))
def test_eq4_is_at_most_mean_and_median_of_a_full_map(c: np.ndarray) -> None:
    v = map_credibility(c)
    assert 0.0 <= v <= 1.0
    assert v <= c.mean() + 1e-12 and v <= np.median(c) + 1e-12


def test_eq6_weights() -> None:
    w = distance_weights(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(w, [1.0, 1 / 1.5, 0.5])
    np.testing.assert_array_equal(distance_weights(np.zeros(4)), np.ones(4))
    with pytest.raises(ValueError, match="k_l"):
        distance_weights(np.ones(2), "linear")


def _map(elev: np.ndarray, cred: np.ndarray, cell_m: float = 0.05) -> FootMap:
    n = elev.shape[0]
    return FootMap(elev, cred, np.array([-n * cell_m / 2, -n * cell_m / 2]), cell_m, (-1.0, 1.0))


def test_border_cell_needs_twice_the_centre_credibility() -> None:
    n = 7
    elev = np.zeros((n, n))
    cred = np.zeros((n, n))
    cred[3, 3] = 0.3  # centre
    cred[0, 0] = 0.6  # a corner: the farthest cell, weight 1/2
    d = decide(_map(elev, cred), (0.0, 0.0, 0.0), cred_min=0.25)
    # 0.6 * 0.5 == 0.3 * 1: a tie, which goes to the cell nearest P_v
    assert d.chosen_cell == (3, 3)
    cred[0, 0] = 0.61
    d = decide(_map(elev, cred), (0.0, 0.0, 0.0), cred_min=0.25)
    assert d.chosen_cell == (0, 0)
    np.testing.assert_allclose(d.chosen_m, [-0.15, -0.15, 0.0])


def test_ties_go_to_the_nearest_then_the_lower_index() -> None:
    elev = np.zeros((3, 3))
    cred = np.full((3, 3), 0.5)
    cred[1, 1] = 0.0
    dist = np.array([[2.0, 1.0, 2.0], [1.0, 0.0, 1.0], [2.0, 1.0, 2.0]])
    # the four edge cells score 0.5 / 1.5 each, the corners 0.25: lowest index among edges
    assert choose(elev, cred, dist).cell == (0, 1)


def test_undefined_cells_are_never_chosen() -> None:
    elev = np.full((3, 3), np.nan)
    cred = np.full((3, 3), 0.9)
    elev[2, 2] = 0.1
    cred[2, 2] = 0.05
    d = decide(_map(elev, cred), (0.0, 0.0, 0.0), cred_min=0.25)
    assert d.chosen_cell == (2, 2) and d.foothold == "chosen" and d.height_m == 0.1
    assert d.n_defined == 1 and d.n_cells == 9


def test_all_undefined_gives_none_and_keeps_the_nominal() -> None:
    d = decide(_map(np.full((7, 7), np.nan), np.zeros((7, 7))), (1.0, 2.0, 0.3), cred_min=0.25,
               leg="LF", t_ns=5)
    assert d.foothold == "none" and d.chosen_cell is None
    assert all(math.isnan(v) for v in d.chosen_m) and math.isnan(d.height_m)
    np.testing.assert_array_equal(d.nominal_m, [1.0, 2.0, 0.3])
    assert d.cred_l == 0.0 and d.scan_request and d.n_defined == 0


def test_scan_request_at_or_below_cred_min() -> None:
    cred = np.full((3, 3), 0.25)
    elev = np.zeros((3, 3))
    assert decide(_map(elev, cred), (0, 0, 0), cred_min=0.25).scan_request
    assert not decide(_map(elev, cred), (0, 0, 0), cred_min=0.24).scan_request


def test_edge_margin_avoids_cells_at_a_step_edge() -> None:
    from aigtool.footholds.decide import EDGE_FACTOR, edge_factors

    elev = np.zeros((3, 3))
    elev[2, :] = 0.10  # a 10 cm step along the last row
    f = edge_factors(elev)
    np.testing.assert_array_equal(f[0], 1.0)
    np.testing.assert_array_equal(f[1:], EDGE_FACTOR)  # both sides of the edge
    cred = np.full((3, 3), 0.5)
    cred[1, 1] = 0.6  # the centre (at the edge) is the most credible cell
    dist = np.hypot(*np.meshgrid(np.arange(3) - 1.0, np.arange(3) - 1.0, indexing="ij"))
    assert choose(elev, cred, dist, "paper").cell == (1, 1)
    assert choose(elev, cred, dist, "edge").cell == (0, 1)  # off the edge, nearest
    # an undefined neighbour is no edge
    elev[0, 0] = np.nan
    assert edge_factors(elev)[0, 1] == 1.0


def test_edge_choice_stays_within_the_leg_s_workspace() -> None:
    # 7 x 7 cells of 5 cm centred on (0, 0): cell [i, j] has its centre at (0.05 (i - 3), ...).
    elev = np.zeros((7, 7))
    cred = np.full((7, 7), 0.3)
    cred[6, 3] = 1.0  # the most credible cell, 15 cm from P_v's cell (3, 3)
    p_v = (0.0, 0.0, 0.0)
    assert decide(_map(elev, cred), p_v, cred_min=0.25, k_l="edge").chosen_cell == (6, 3)
    # a workspace of 10 cm around the centre of cell (2, 3) leaves it out: the best within
    d = decide(_map(elev, cred), p_v, cred_min=0.25, k_l="edge",
               workspace_xy_m=(-0.05, 0.0), workspace_m=0.10)
    assert d.chosen_cell == (3, 3)
    np.testing.assert_allclose(d.workspace_xy_m, [-0.05, 0.0])
    # eq. 5 as published does not know the workspace
    d = decide(_map(elev, cred), p_v, cred_min=0.25, k_l="paper",
               workspace_xy_m=(-0.05, 0.0), workspace_m=0.10)
    assert d.chosen_cell == (6, 3)
    # no defined cell within it: the choice among all the defined cells
    elev[:5] = np.nan
    d = decide(_map(elev, cred), p_v, cred_min=0.25, k_l="edge",
               workspace_xy_m=(-0.05, 0.0), workspace_m=0.10)
    assert d.chosen_cell == (6, 3)


def test_the_workspace_centre_is_the_nominal_foot_advanced_by_a_share_of_the_step() -> None:
    from types import SimpleNamespace

    from aigtool.footholds import workspace_centre

    feet = np.zeros((6, 3))
    feet[0] = (0.2, 0.3, -0.1)  # LF
    yaw = math.pi / 2
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    pose[:3, 3] = (1.0, 2.0, 0.5)
    c = workspace_centre(SimpleNamespace(nominal_feet_m=feet), "LF", pose, (0.0, 0.12), 0.75)
    np.testing.assert_allclose(c, [1.0 - 0.3, 2.0 + 0.2 + 0.09])
    assert workspace_centre(None, "LF", pose, (0.0, 0.12), 0.75) is None


def test_a_cell_inside_a_gradual_rise_is_at_an_edge() -> None:
    from aigtool.footholds.decide import EDGE_FACTOR, edge_factors

    # 2 cm from cell to cell: no neighbour jumps by more than 3 cm, but the middle column
    # lies between heights 4 cm apart (a blurred step edge)
    elev = np.tile([0.0, 0.02, 0.04], (3, 1))
    f = edge_factors(elev)
    np.testing.assert_array_equal(f[:, 1], EDGE_FACTOR)
    np.testing.assert_array_equal(f[:, [0, 2]], 1.0)


def test_the_aim_moves_away_from_the_edge_within_the_chosen_cell() -> None:
    from aigtool.footholds.decide import AIM_SHIFT, aim_offset

    elev = np.zeros((3, 3))
    elev[2, :] = 0.10  # a step up along the last row
    np.testing.assert_allclose(aim_offset(elev, (1, 1), 0.05), [-AIM_SHIFT * 0.05, 0.0])
    np.testing.assert_array_equal(aim_offset(elev, (0, 1), 0.05), [0.0, 0.0])
    elev[0, :] = 0.10  # and along the first: both sides, no move
    np.testing.assert_array_equal(aim_offset(elev, (1, 1), 0.05), [0.0, 0.0])
    # decide aims there with the edge margin, at the centre with eq. 5 as published
    elev = np.zeros((3, 3))
    elev[2, :] = 0.10
    cred = np.full((3, 3), 0.1)
    cred[1, 1] = 1.0
    fm = FootMap(elev, cred, np.array([-0.075, -0.075]), 0.05, (-1.0, 1.0))
    d = decide(fm, (0, 0, 0), cred_min=0.25, k_l="edge")
    assert d.chosen_cell == (1, 1)
    np.testing.assert_allclose(d.chosen_m, [-AIM_SHIFT * 0.05, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(decide(fm, (0, 0, 0), cred_min=0.25, k_l="paper").chosen_m,
                               [0.0, 0.0, 0.0], atol=1e-12)
