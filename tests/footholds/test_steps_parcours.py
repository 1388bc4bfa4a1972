"""Steps, and the decisions on a short simulated parcours against the simulator's truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from aigtool.config import LEG_NAMES
from aigtool.footholds import StepPlanner, detect_steps, nominal_position
from aigtool.report.decisions import COLUMNS, load_foot_maps, read_decisions_csv


def test_detect_steps_pairs_liftoff_and_touchdown() -> None:
    t = np.array([0, 1, 2, 3, 4, 5, 6, 0, 1, 2, 3])
    leg = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1])
    stance = np.array([1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0], dtype=bool)
    s = detect_steps(t, leg, stance, n_legs=2)
    # leg 0 lifts at 2 (lands at 4) and at 5 (never lands); leg 1 starts in swing, lifts at 3
    assert s.leg.tolist() == [0, 1, 0]
    assert s.t_liftoff_ns.tolist() == [2, 3, 5]
    assert s.t_touchdown_ns.tolist() == [4, -1, -1]


def test_step_vector_rule() -> None:
    planner = StepPlanner()
    pose = np.eye(4)
    assert planner.step("LF", pose).tolist() == [0.0, 0.0]  # nothing known yet
    pose[:2, 3] = (0.12, 0.01)
    np.testing.assert_allclose(planner.step("LF", pose), [0.12, 0.01])  # one gait cycle
    np.testing.assert_allclose(planner.step("RM", pose), [0.12, 0.01])  # borrowed
    np.testing.assert_allclose(nominal_position([1.0, 2.0, 0.3], [0.12, 0.01]),
                               [1.12, 2.01, 0.3])


def test_fixed_step_is_in_the_heading_frame() -> None:
    yaw = math.pi / 2
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    np.testing.assert_allclose(StepPlanner((0.1, 0.02)).step("LF", pose), [-0.02, 0.1],
                               atol=1e-12)


def test_a_decision_for_every_liftoff(parcours_build: tuple[Path, Path]) -> None:
    build, truth_csv = parcours_build
    rows = read_decisions_csv(build / "decisions.csv")
    assert (build / "decisions.csv").read_text().splitlines()[0] == ",".join(COLUMNS)
    truth = pd.read_csv(truth_csv)
    td = truth[truth.kind == "touchdown"]
    t_first = int(td.t_ns.min())
    for leg in LEG_NAMES:
        n_truth = int(((td.leg == leg) & (td.t_ns > t_first)).sum())
        n_rows = sum(1 for r in rows if r["leg"] == leg)
        # every truth touch-down after the start is preceded by one lift-off; the log may end
        # with a leg in the air
        assert n_rows in (n_truth, n_truth + 1), leg
    assert [r["index"] for r in rows] == list(range(len(rows)))
    assert [r["t_ns"] for r in rows] == sorted(r["t_ns"] for r in rows)
    layers, cell_m = load_foot_maps(build / "footholds.aig")
    assert layers["footmap/elevation_m"].shape == (len(rows), 7, 7) and cell_m == 0.05


def test_chosen_heights_near_the_truth(parcours_build: tuple[Path, Path]) -> None:
    """The step height chosen (chosen - lifting foot, odom) vs the true one, within 2 cm."""
    build, truth_csv = parcours_build
    rows = read_decisions_csv(build / "decisions.csv")
    truth = pd.read_csv(truth_csv)
    td = truth[truth.kind == "touchdown"]
    errors, ups = [], []
    for r in rows:
        g = td[td.leg == r["leg"]]
        after, before = g[g.t_ns > r["t_ns"]], g[g.t_ns <= r["t_ns"]]
        if len(after) == 0 or len(before) == 0 or r["foothold"] == "none":
            continue
        true_rise = float(after.z.iloc[0] - before.z.iloc[-1])
        errors.append(abs((r["height_m"] - r["nominal_z"]) - true_rise))
        ups.append(true_rise > 0.02)
    share = float(np.mean(np.array(errors) <= 0.02))
    assert len(errors) > 60 and any(ups)
    assert share >= 0.9, share


def test_lift_is_the_lifting_foot_and_its_height_does_not_drift(
        parcours_build: tuple[Path, Path]) -> None:
    """lift_* is P_a (P_v less the step); against the truth's foot standing there, its height
    stays within 1 cm over the walk: the calibrated IMU leaves leg odometry no z drift."""
    build, truth_csv = parcours_build
    rows = read_decisions_csv(build / "decisions.csv")
    truth = pd.read_csv(truth_csv)
    td = truth[truth.kind == "touchdown"]
    ground = float(td[td.t_ns == td.t_ns.min()].z.min())
    dz = []
    for r in rows:
        assert r["lift_z"] == r["nominal_z"]
        g = td[(td.leg == r["leg"]) & (td.t_ns <= r["t_ns"])]
        dz.append(r["lift_z"] - (float(g.z.iloc[-1]) - ground))
    assert len(dz) > 60
    assert float(np.mean(np.abs(dz) <= 0.01)) >= 0.95, np.max(np.abs(dz))


def test_step_planner_on_floats_equals_the_step_on_arrays() -> None:
    """The planner's float arithmetic against the same rule on numpy arrays, bit for bit."""
    import math

    from aigtool.footholds.steps import RETRY_FRACTION

    rng = np.random.default_rng(4)
    planner = StepPlanner()
    last: dict[str, np.ndarray] = {}
    leg_step: dict[str, np.ndarray] = {}
    latest = None
    for k in range(400):
        leg = ["LF", "LM", "RR"][int(rng.integers(0, 3))]
        pose = np.eye(4)
        pose[:2, 3] = rng.normal(0, 3, 2) if k % 7 else last.get(leg, np.zeros(2)) + 1e-3
        got = planner.step(leg, pose)
        body_xy = pose[:2, 3].copy()
        prev = last.get(leg)
        last[leg] = body_xy
        if prev is not None:
            step = body_xy - prev
            again = leg_step.get(leg)
            if again is not None and math.hypot(*step) < RETRY_FRACTION * math.hypot(*again):
                want = again.copy()
            else:
                latest, leg_step[leg], want = step.copy(), step.copy(), step
        else:
            want = latest.copy() if latest is not None else np.zeros(2)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), k
