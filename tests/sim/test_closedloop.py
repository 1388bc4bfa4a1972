"""The closed loop: swing physics on hand-built terrain, policies, decisions rebuilt by build."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aigtool.build import run_build
from aigtool.closedloop import OUTCOME_COLUMNS, ClosedLoopResult, run_closed_loop, write_closed_loop
from aigtool.commands.simulate import command
from aigtool.config import load_config
from aigtool.footholds import StepPlanner
from aigtool.report.decisions import decision_rows, decisions_csv
from aigtool.rules import load_rules
from aigtool.sim.policies import POLICIES, parse_policies
from aigtool.sim.simulate import settings_from_config
from aigtool.sim.swing import execute_swing, plan_swing
from aigtool.sim.terrain import Box, Plane, Terrain

CFG = load_config(None)
CLEAR = CFG.sim.swing_clearance_m


def terrain(*boxes: Box) -> Terrain:
    return Terrain("test", (Plane(0.0), *boxes), np.array([[0.0, 0.0], [1.0, 0.0]]),
                   (0.0, 1.0, -1.0, 1.0))


START = np.array([0.0, 0.0, 0.0])
RISER = Box(0.06, 1.0, -1.0, 1.0, 0.10)  # a 10 cm step up 6 cm ahead of the foot


def test_a_blind_step_strikes_the_riser_and_an_aig_step_does_not() -> None:
    ground = terrain(RISER)
    # blind: the nominal foothold 12 cm ahead, the ground expected at the lift height
    blind = plan_swing(START, [0.12, 0.0, 0.0], [], CLEAR)
    hit = execute_swing(ground, blind, np.zeros(3))
    assert hit.outcome == "stumble" and hit.u < 0.7
    # the elevator reflex sets the foot down at the planned point, on the step
    np.testing.assert_allclose(hit.foot_m, [0.12, 0.0, 0.10], atol=1e-9)
    # aig: the map knows the step (heights along the way), the foothold on top of it
    aig = plan_swing(START, [0.12, 0.0, 0.10], [0.0, 0.10, 0.10], CLEAR)
    ok = execute_swing(ground, aig, np.zeros(3))
    assert ok.outcome == "expected" and abs(ok.dz_m) < 1e-6
    np.testing.assert_allclose(ok.foot_m, [0.12, 0.0, 0.10], atol=1e-6)


def test_a_foothold_below_the_step_top_is_a_collision_during_the_descent() -> None:
    # the map holds the top 5 cm too low: the foot meets it 5 cm early, on its way down
    plan = plan_swing(START, [0.12, 0.0, 0.05], [0.10], CLEAR)
    c = execute_swing(terrain(RISER), plan, np.zeros(3))
    assert c.outcome == "collision" and c.u >= 0.7
    assert c.dz_m == pytest.approx(0.05, abs=1e-6)


def test_a_pit_gives_an_early_positive_and_the_foot_searches_down() -> None:
    # the floor z = 0 with a slot 8 cm deep at x = 0.10-0.14 m
    ground = Terrain("pit", (Plane(-0.08), Box(-1.0, 0.10, -1.0, 1.0, 0.0),
                             Box(0.14, 1.0, -1.0, 1.0, 0.0)), np.array([[0.0, 0.0], [1.0, 0.0]]),
                     (0.0, 1.0, -1.0, 1.0))
    plan = plan_swing(START, [0.12, 0.0, 0.0], [0.0], CLEAR)
    c = execute_swing(ground, plan, np.zeros(3))
    assert c.outcome == "early" and c.dz_m == pytest.approx(-0.08)
    np.testing.assert_allclose(c.foot_m, [0.12, 0.0, -0.08], atol=1e-9)


def test_odometry_error_shifts_the_true_swing() -> None:
    # the robot believes itself 4 cm further than it is: its foothold just past the riser
    # (believed 0.08, true 0.04) is really in front of it, on the floor: early positive
    plan = plan_swing(START, [0.08, 0.0, 0.10], [0.10], CLEAR)
    c = execute_swing(terrain(RISER), plan, np.array([-0.04, 0.0, 0.0]))
    assert c.outcome == "early" and c.foot_m[0] == pytest.approx(0.04)


def test_a_retry_lift_off_keeps_the_leg_s_step() -> None:
    planner = StepPlanner()
    pose = np.eye(4)
    planner.step("LF", pose)
    pose[0, 3] = 0.12
    np.testing.assert_allclose(planner.step("LF", pose), [0.12, 0.0])
    pose[0, 3] = 0.121  # lifted again after a scan, the body nearly where it was
    np.testing.assert_allclose(planner.step("LF", pose), [0.12, 0.0])
    pose[0, 3] = 0.241
    np.testing.assert_allclose(planner.step("LF", pose), [0.12, 0.0])


def test_policies_parse() -> None:
    assert [p.name for p in parse_policies("aig, blind")] == ["aig", "blind"]
    with pytest.raises(ValueError, match="unknown policy magic; expected a comma list of aig"):
        parse_policies("aig,magic")
    with pytest.raises(ValueError, match="repeats"):
        parse_policies("aig,aig")


@pytest.fixture(scope="module")
def stairs_run() -> ClosedLoopResult:
    settings = settings_from_config(CFG, "stairs", duration_s=9.0)
    return run_closed_loop(settings, CFG, load_rules(None), POLICIES["aig"])


def test_a_closed_loop_log_rebuilds_to_the_same_decisions(stairs_run: ClosedLoopResult,
                                                          tmp_path: Path) -> None:
    write_closed_loop([stairs_run], tmp_path / "cl", ["mcap", "serial"], cfg=CFG)
    assert (tmp_path / "cl" / "outcomes.csv").read_text().splitlines()[0] == \
        ",".join(OUTCOME_COLUMNS)
    in_loop = decisions_csv(decision_rows(stairs_run.decisions))
    assert len(stairs_run.decisions) > len(stairs_run.steps) > 10  # some were decided again
    for log in ("stairs.mcap", "stairs.serial"):
        run_build(tmp_path / "cl" / log, tmp_path / "b", CFG, load_rules(None), force=True)
        assert (tmp_path / "b" / "decisions.csv").read_text() == in_loop, log
    # metrics finds the outcomes beside the build's log
    import json

    from aigtool.commands.metrics import command as metrics

    res = CliRunner().invoke(metrics, ["--build", str(tmp_path / "b"), "--survey",
                                       str(tmp_path / "cl" / "survey.ply"), "--json"])
    assert res.exit_code == 0, res.output
    closed = json.loads(res.output)["closed_loop"]
    assert closed["policies"]["aig"]["all"]["steps"] == len(stairs_run.steps)


def test_an_honoured_scan_raises_cred_l(stairs_run: ClosedLoopResult) -> None:
    # a retry is the same leg deciding again at its next decision while the step waits (one
    # square: 1.08 s later; a gait cycle is 2 s, less the few readings by which the contact
    # detector's debouncing may shift a lift-off)
    by_leg: dict[str, list] = {}
    for d in stairs_run.decisions:
        by_leg.setdefault(d.leg, []).append(d)
    pairs = [(a, b) for ds in by_leg.values() for a, b in zip(ds, ds[1:], strict=False)
             if a.scan_request and b.t_ns - a.t_ns < 1_500_000_000]
    assert pairs
    raised = [b.cred_l > a.cred_l for a, b in pairs]
    assert sum(raised) > len(raised) / 2, [(a.cred_l, b.cred_l) for a, b in pairs]
    assert stairs_run.stats["scan_wait_s"] > 0


def invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(command, list(args))
    return result.exit_code, result.output


def test_bad_policy_or_terrain_is_one_error_line_and_exit_2(tmp_path: Path) -> None:
    code, text = invoke("--closed-loop", "--terrain", "flat", "--policy", "aig,magic",
                        "-o", str(tmp_path / "x"))
    errors = [line for line in text.splitlines() if line.startswith("Error")]
    assert code == 2 and len(errors) == 1 and "unknown policy magic" in errors[0]
    code, text = invoke("--closed-loop", "--terrain", "moon", "-o", str(tmp_path / "x"))
    assert code == 2 and "moon" in text
    assert not (tmp_path / "x").exists()


def test_an_interrupted_write_leaves_no_output(stairs_run: ClosedLoopResult, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import aigtool.sim.outputs as outputs

    def stop(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(outputs, "write_all_outputs", stop)
    with pytest.raises(KeyboardInterrupt):
        write_closed_loop([stairs_run], tmp_path / "cl", ["serial"], cfg=CFG)
    assert list(tmp_path.iterdir()) == []


def test_cli_writes_one_directory_per_policy(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code, text = invoke("--closed-loop", "--terrain", "flat", "--duration", "5", "--policy",
                        "blind,feet", "--format", "serial", "-o", str(out), "--quiet")
    assert code == 0, text
    assert sorted(p.name for p in out.iterdir()) == ["blind", "feet"]
    names = sorted(p.name for p in (out / "feet").iterdir())
    assert names == ["flat.serial", "outcomes.csv", "sim.json", "survey.csv", "survey.ply",
                     "truth.csv"]
    rows = (out / "blind" / "outcomes.csv").read_text().splitlines()[1:]
    assert rows and all(",blind," in r and ",expected," in r for r in rows)  # flat ground


def test_an_edge_policy_log_rebuilds_with_its_configuration(tmp_path: Path) -> None:
    from dataclasses import replace

    settings = settings_from_config(CFG, "stairs", duration_s=6.0)
    res = run_closed_loop(settings, CFG, load_rules(None), POLICIES["edge"])
    write_closed_loop([res], tmp_path / "cl", ["serial"], cfg=CFG)
    cfg_edge = replace(CFG, footholds=replace(CFG.footholds, k_l="edge"))
    run_build(tmp_path / "cl" / "stairs.serial", tmp_path / "b", cfg_edge, load_rules(None),
              force=True)
    assert (tmp_path / "b" / "decisions.csv").read_text() == \
        decisions_csv(decision_rows(res.decisions))


def test_a_map_model_policy_log_rebuilds_with_that_model(tmp_path: Path) -> None:
    settings = settings_from_config(CFG, "stairs", duration_s=6.0)
    res = run_closed_loop(settings, CFG, load_rules(None), POLICIES["logodds"])
    assert res.decisions
    write_closed_loop([res], tmp_path / "cl", ["serial"], cfg=CFG)
    run_build(tmp_path / "cl" / "stairs.serial", tmp_path / "b", CFG, load_rules(None),
              force=True, model="logodds")
    assert (tmp_path / "b" / "decisions.csv").read_text() == \
        decisions_csv(decision_rows(res.decisions))
    aig = run_closed_loop(settings, CFG, load_rules(None), POLICIES["aig"])
    # The model changes the map the decisions read: not every decision is the AIG's.
    assert decision_rows(aig.decisions) != decision_rows(res.decisions)
