"""Map and foothold metrics on analytic grids and hand-made decisions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aigtool.report.metrics import (
    DECISION_COLUMNS,
    MapGrid,
    MetricsError,
    StartPose,
    classify_footholds,
    corridor_mask,
    distance_to_edges,
    edge_points,
    foot_frame,
    foothold_metrics,
    map_metrics,
    path_from_decisions,
    read_decisions,
    read_truth,
    read_truth_feet,
    to_json,
)

RES = 0.05


def grid(elev: np.ndarray, cred: np.ndarray, cred_min: float = 0.25) -> MapGrid:
    return MapGrid(elev.astype(np.float64), cred.astype(np.float64), 0, 0, RES, cred_min)


def test_map_metrics_exact_on_a_known_error() -> None:
    survey = np.zeros((4, 4))
    elev = np.zeros((4, 4))
    elev[0, :] = 0.04  # 4 cells 4 cm too high: false obstacles
    elev[1, :] = -0.01
    elev[3, 3] = np.nan
    cred = np.full((4, 4), 0.5)
    cred[2, :] = 0.1  # defined but unclassified
    m = map_metrics(grid(elev, cred), survey, path_xy_m=None)
    # compared: rows 0, 1 and row 3 without [3, 3] = 11 cells
    assert m["cells"]["compared"] == 11
    errs = np.array([0.04] * 4 + [-0.01] * 4 + [0.0] * 3)
    assert m["elevation_mae_m"] == pytest.approx(np.abs(errs).mean())
    assert m["elevation_rmse_m"] == pytest.approx(math.sqrt((errs**2).mean()))
    assert m["elevation_p95_m"] == pytest.approx(np.percentile(np.abs(errs), 95))
    assert m["false_obstacle_rate"] == pytest.approx(4 / 11)
    assert m["unclassified_fraction"] == pytest.approx(4 / 15)
    assert m["coverage"] is None
    # rank correlation over defined+surveyed cells: the unclassified row has error 0
    assert m["spearman_rho"] is not None
    assert sum(b["cells"] for b in m["credibility_bins"]) == 15


def test_coverage_counts_classified_cells_in_the_corridor() -> None:
    survey = np.zeros((10, 10))
    elev = np.full((10, 10), np.nan)
    elev[:, 5] = 0.0  # the row of cells at y = 0.275 m is mapped
    cred = np.where(np.isfinite(elev), 0.9, 0.0)
    path = np.array([[0.0, 0.275], [0.5, 0.275]])
    m = map_metrics(grid(elev, cred), survey, path_xy_m=path, corridor_m=0.06)
    # corridor: cells whose centre is within 6 cm of y = 0.275: rows 4, 5, 6 -> 30 cells
    assert m["cells"]["corridor"] == 30
    assert m["coverage"] == pytest.approx(1 / 3)


def test_corridor_mask_distance_to_a_polyline() -> None:
    mask = corridor_mask([[0.0, 0.0], [1.0, 0.0]], -10, -10, (40, 20), RES, 0.1)
    centres_y = (np.arange(-10, 10) + 0.5) * RES
    assert mask[15].tolist() == (np.abs(centres_y) <= 0.1).tolist()  # x = 0.275, mid-path


def test_edges_of_a_step_and_distances() -> None:
    survey = np.zeros((10, 4))
    survey[5:, :] = 0.08  # step up between cell x 4 and 5: the edge is at x = 0.25 m
    edges = edge_points(survey, 0, 0, RES, 0.03)
    assert len(edges) == 4 and np.all(edges[:, 0] == pytest.approx(0.25))
    d = distance_to_edges([[0.1, 0.075], [0.25, 0.075], [np.nan, 0.0]], edges)
    assert d[0] == pytest.approx(0.15) and d[1] == pytest.approx(0.0) and np.isnan(d[2])
    assert np.isinf(distance_to_edges([[0.0, 0.0]], np.zeros((0, 2)))[0])


def write_decisions(path: Path, rows: list[dict[str, object]]) -> Path:
    lines = [",".join(DECISION_COLUMNS)]
    for i, r in enumerate(rows):
        chosen = r.get("chosen", True)
        cx, cy, cz = r.get("chosen_xyz", (r["x"], r["y"], r["z"]))  # type: ignore[misc]
        lx, ly, lz = r.get("lift", ("", "", ""))  # type: ignore[misc]
        vals = {"index": i, "t_ns": r.get("t_ns", 1_000_000_000 + i * 10_000_000),
                "leg": r["leg"], "lift_x": lx, "lift_y": ly, "lift_z": lz,
                "nominal_x": r["x"], "nominal_y": r["y"], "nominal_z": r.get("nz", 0.0),
                "chosen_x": cx if chosen else "", "chosen_y": cy if chosen else "",
                "chosen_z": cz if chosen else "", "height_m": cz if chosen else "",
                "cred_L": r.get("cred", 0.5), "scan_request": str(r.get("scan", False)).lower(),
                "n_defined": 49 if chosen else 0, "n_cells": 49,
                "foothold": "chosen" if chosen else "none"}
        lines.append(",".join(str(vals[c]) for c in DECISION_COLUMNS))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_foothold_outcomes_from_truth_like_rows(tmp_path: Path) -> None:
    # a floor at 0 and a step of 8 cm from x = 0.5 m; touch-downs as truth.csv lists them
    survey = np.zeros((20, 10))
    survey[10:, :] = 0.08
    rows = [
        {"leg": "LF", "x": 0.225, "y": 0.225, "z": 0.0},  # expected
        {"leg": "LF", "x": 0.625, "y": 0.225, "z": 0.08, "nz": 0.0},  # expected, upward
        {"leg": "RF", "x": 0.625, "y": 0.125, "z": 0.03, "nz": 0.0},  # 5 cm higher: collision
        {"leg": "LR", "x": 0.225, "y": 0.125, "z": 0.06, "scan": True},  # 6 cm lower: early
        {"leg": "RR", "x": 0.325, "y": 0.125, "z": 0.0, "chosen": False},  # no foothold
        {"leg": "RM", "x": 5.0, "y": 5.0, "z": 0.0},  # outside the survey
    ]
    dec = read_decisions(write_decisions(tmp_path / "decisions.csv", rows))
    assert len(dec) == 6 and dec.scan_request.tolist() == [False] * 3 + [True] + [False] * 2
    outcome, dz = classify_footholds(dec, survey, 0, 0, RES, 0.02)
    assert outcome.tolist() == ["expected", "expected", "collision", "early", "none",
                                "unsurveyed"]
    assert dz[2] == pytest.approx(0.05) and dz[3] == pytest.approx(-0.06)
    f = foothold_metrics(dec, survey, 0, 0, RES, tolerance_m=0.02)
    assert f["count"] == 6 and f["judged"] == 4 and f["none"] == 1 and f["unsurveyed"] == 1
    assert (f["expected"], f["collision"], f["early"]) == (0.5, 0.25, 0.25)
    assert f["scan_request_share"] == pytest.approx(1 / 6)
    assert f["per_leg"]["LF"]["expected"] == 1.0 and f["per_leg"]["RF"]["collision"] == 1.0
    assert f["steps"]["up"]["count"] == 2 and f["steps"]["up"]["expected"] == 0.5
    # the two on the step stand 12.5 cm from its edge at x = 0.5 m
    assert f["per_leg"]["LF"]["edge_distance"]["chosen_median_m"] == pytest.approx(
        (0.275 + 0.125) / 2)
    # a wider tolerance turns the collision and the early positive into expected steps
    f2 = foothold_metrics(dec, survey, 0, 0, RES, tolerance_m=0.07)
    assert f2["expected"] == 1.0
    assert '"collision": 0.0' in to_json({"x": f2})


def test_foot_frame_judges_where_the_drifted_robot_puts_its_foot(tmp_path: Path) -> None:
    # a step of 8 cm from x = 0.5 m. The odometry has drifted +4 cm in x and +1 cm in z by
    # the time of the decision, and the map drifted with it: it puts the edge at 0.54 m. The
    # foot stands truly at x = 0.32 m on the floor (the truth's touch-down), the robot thinks
    # at 0.36 m, z 0.01, and plans to step 15 cm onto the floor cell at 0.51 m (its map: floor,
    # z 0.01); it really comes down at 0.47 m, on the floor, where it expected it.
    survey = np.zeros((20, 10))
    survey[10:, :] = 0.08
    truth = tmp_path / "truth.csv"
    truth.write_text("kind,t_ns,leg,x,y,z,roll,pitch,yaw\n"
                     "body,1000000000,,0.0,0.0,0.18,0,0,0\n"
                     "touchdown,1000000000,LF,0.0,0.225,0.0,,,\n"
                     "touchdown,1500000000,LF,0.32,0.225,0.0,,,\n"
                     "touchdown,3000000000,LF,0.62,0.225,0.08,,,\n")
    rows = [{"leg": "LF", "t_ns": 2_000_000_000, "lift": (0.36, 0.225, 0.01),
             "x": 0.48, "y": 0.225, "z": 0.0, "nz": 0.01, "chosen_xyz": (0.51, 0.225, 0.01)},
            # the same plan onto the mapped step top at 0.56 m (truly 0.52 m, on the step)
            {"leg": "LF", "t_ns": 2_000_000_000, "lift": (0.36, 0.225, 0.01),
             "x": 0.48, "y": 0.225, "z": 0.0, "nz": 0.01, "chosen_xyz": (0.56, 0.225, 0.09)},
            # a mapped floor cell that truly lies on the step: the foot hits it
            {"leg": "LF", "t_ns": 2_000_000_000, "lift": (0.36, 0.225, 0.01),
             "x": 0.48, "y": 0.225, "z": 0.0, "nz": 0.01, "chosen_xyz": (0.56, 0.225, 0.01)}]
    dec = read_decisions(write_decisions(tmp_path / "decisions.csv", rows))
    feet = read_truth_feet(truth)
    assert feet is not None and len(feet.t_ns) == 3
    np.testing.assert_allclose(feet.standing(["LF", "LF"], [1_200_000_000, 2_000_000_000]),
                               [[0.0, 0.225, 0.0], [0.32, 0.225, 0.0]])
    ff = foot_frame(dec, feet)
    np.testing.assert_allclose(ff.target_m[0], [0.47, 0.225, 0.0], atol=1e-12)
    np.testing.assert_allclose(ff.target_m[1], [0.52, 0.225, 0.08], atol=1e-12)
    in_map, _ = classify_footholds(dec, survey, 0, 0, RES, 0.02)
    in_foot, dz = classify_footholds(dec, survey, 0, 0, RES, 0.02, frame=ff)
    # at its map coordinates the first foothold looks like a collision (0.51 m is on the step)
    assert in_map.tolist() == ["collision", "expected", "collision"]
    assert in_foot.tolist() == ["expected", "expected", "collision"]
    assert dz[0] == pytest.approx(0.0) and dz[2] == pytest.approx(0.08)
    f = foothold_metrics(dec, survey, 0, 0, RES, frame=ff)
    assert f["frame"] == "foot" and f["expected"] == pytest.approx(2 / 3)
    # up and level are told apart by the true rise from the lifting foot
    assert f["steps"]["up"]["count"] == 2 and f["steps"]["level"]["count"] == 1
    assert foothold_metrics(dec, survey, 0, 0, RES)["frame"] == "map"


def test_decisions_of_an_older_build_read_without_lift(tmp_path: Path) -> None:
    f = write_decisions(tmp_path / "d.csv", [{"leg": "LF", "x": 0.1, "y": 0.1, "z": 0.0}])
    lines = f.read_text().splitlines()
    cols = lines[0].split(",")
    keep = [i for i, c in enumerate(cols) if not c.startswith("lift_")]
    f.write_text("\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n")
    dec = read_decisions(f)
    assert len(dec) == 1 and np.isnan(dec.lift_m).all() and dec.nominal_m[0, 0] == 0.1


def test_read_decisions_errors_name_file_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "d.csv"
    f.write_text("index,t_ns,leg\n")
    with pytest.raises(MetricsError, match=r"d\.csv: line 1: expected header index,t_ns"):
        read_decisions(f)
    write_decisions(f, [{"leg": "LF", "x": 0.1, "y": 0.1, "z": 0.0}])
    text = f.read_text().replace(",LF,", ",XX,")
    f.write_text(text)
    with pytest.raises(MetricsError, match=r"d\.csv: line 2, column leg: expected a leg of LF"):
        read_decisions(f)
    f.write_text(text.replace(",XX,", ",LF,").replace("chosen\n", "maybe\n"))
    with pytest.raises(MetricsError, match=r"line 2, column foothold: expected chosen or none"):
        read_decisions(f)
    with pytest.raises(MetricsError, match=r"missing\.csv: no such file"):
        read_decisions(tmp_path / "missing.csv")


def test_path_from_decisions_is_the_mean_of_the_latest_feet(tmp_path: Path) -> None:
    legs = ["LF", "LM", "LR", "RF", "RM", "RR"]
    ys = [0.3, 0.3, 0.3, -0.3, -0.3, -0.3]
    xs = [0.3, 0.0, -0.3, 0.3, 0.0, -0.3]
    rows = [{"leg": leg, "x": x + 1.0, "y": y, "z": 0.0}
            for leg, x, y in zip(legs, xs, ys, strict=True)]
    dec = read_decisions(write_decisions(tmp_path / "d.csv", rows))
    np.testing.assert_allclose(path_from_decisions(dec), [[1.0, 0.0]], atol=1e-12)


def test_truth_start_pose_moves_the_survey_into_odom(tmp_path: Path) -> None:
    f = tmp_path / "truth.csv"
    f.write_text("kind,t_ns,leg,x,y,z,roll,pitch,yaw\n"
                 f"body,1000,,0.5,0.2,0.18,0,0,{math.pi / 2}\n"
                 "touchdown,1000,LF,0.8,0.5,0.01,,,\n"
                 "touchdown,1000,RF,0.8,-0.1,0.02,,,\n"
                 f"body,2000,,0.5,0.3,0.18,0,0,{math.pi / 2}\n")
    path, start = read_truth(f)
    assert path.shape == (2, 2) and start.ground_z_m == 0.01
    assert isinstance(start, StartPose)
    p = start.to_odom(np.array([[0.5, 1.2, 0.11]]))
    # 1 m along the start heading (+y) is x = 1 in odom; heights relative to the start ground
    np.testing.assert_allclose(p, [[1.0, 0.0, 0.10]], atol=1e-12)
    f.write_text("kind,t_ns,x\nbody,1,0\n")
    with pytest.raises(MetricsError, match=r"truth\.csv: expected columns kind, t_ns, x, y"):
        read_truth(f)
