"""`aigtool simulate --closed-loop`: the robot walks on the pipeline's decisions.

At every lift-off the project's own :class:`~aigtool.pipeline.Pipeline`, fed everything the
robot has measured up to that moment (the records the log holds, in the same order), decides
the foothold with the same :class:`~aigtool.footholds.DecisionRecorder` as ``build`` and
``live``. The policy (:mod:`aigtool.sim.policies`) says what is carried out; the simulated leg
(:class:`aigtool.sim.closedloop.ClosedLoopWalk`) swings there through the true terrain and the
outcome comes from that contact. A scan request is honoured (policies with ``scans``): the foot
is set down again, the robot waits while the head sweeps L, and the leg lifts again -- a new
lift-off, so the pipeline decides again on the new readings, and ``aigtool build`` of the log
makes the same decisions (docs/simulator.md, "Closed loop").
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from aigtool.build import pose_source_for
from aigtool.config import LEG_NAMES, Config
from aigtool.errors import OutputError
from aigtool.footholds import Decision, DecisionRecorder, choose
from aigtool.grid.fuzzy import RuleSet
from aigtool.grid.models import make_baseline
from aigtool.pipeline import Pipeline
from aigtool.report.files import atomic_output_dir
from aigtool.sim.closedloop import ClosedLoopWalk, ScanSquare
from aigtool.sim.policies import Policy
from aigtool.sim.simulate import SimSettings, Simulation, Truth, make_survey
from aigtool.sim.swing import SwingPlan, path_heights, plan_swing

__all__ = ["EDGE_M", "MAX_SCANS", "OUTCOME_COLUMNS", "ClosedLoopResult", "StepOutcome",
           "outcomes_csv", "run_closed_loop", "write_closed_loop"]

MAX_SCANS = 2
"""Scans (and decisions again) per step at most; then the step is made on what there is."""
EDGE_M = 0.03
"""A height change larger than this makes a step up, down, or (within a cell) an edge."""
APEX_BELOW_BODY_M = 0.08
"""A swinging foot stays at least this far below the body origin (the leg's fold)."""
WORKSPACE_M = 0.10
"""With ``footholds.workspace_m = 0``: a foothold farther than this from the workspace's centre
is out of the leg's reach."""
OUTCOME_COLUMNS = ("index", "policy", "leg", "kind", "t_liftoff_ns", "t_touchdown_ns",
                   "planned_x", "planned_y", "planned_z", "true_x", "true_y", "true_z", "dz_m",
                   "outcome", "request", "scans", "scan_s", "decision",
                   "foothold")


@dataclass(frozen=True)
class StepOutcome:
    """One step of a closed-loop walk (a row of outcomes.csv; world frame, metres)."""

    index: int
    policy: str
    leg: str
    kind: str            # level, up, down, edge (the true terrain at the nominal foothold)
    t_liftoff_ns: int
    t_touchdown_ns: int
    planned_m: np.ndarray  # the planned touch-down carried into the true world
    true_m: np.ndarray     # where the foot stands after it
    dz_m: float
    outcome: str
    request: bool       # the step's first decision carried a scan request
    scans: int
    scan_s: float        # this step's share of the time the robot waited for scans
    decision: int        # index of the decision carried out in decisions.csv, -1 = none
    foothold: str        # "decision" (the policy's), "reach" or "gait" (see _carry_out)


@dataclass
class ClosedLoopResult:
    """A closed-loop run of one policy: the simulation (log and truth), decisions, steps."""

    policy: Policy
    simulation: Simulation
    decisions: list[Decision]
    steps: list[StepOutcome]
    stats: dict[str, Any]


def _step_kind(walk: ClosedLoopWalk, lift_true: np.ndarray, nominal_true: np.ndarray,
               cell_m: float) -> str:
    h = walk.terrain.height
    k = np.linspace(-cell_m / 2, cell_m / 2, 5)
    gx, gy = np.meshgrid(nominal_true[0] + k, nominal_true[1] + k, indexing="ij")
    around = h(gx, gy)
    if float(around.max() - around.min()) > EDGE_M:
        return "edge"
    dz = float(h(nominal_true[:1], nominal_true[1:2])[0]) - float(lift_true[2])
    return "up" if dz > EDGE_M else "down" if dz < -EDGE_M else "level"


def _cell_height(fm: Any, xy: np.ndarray) -> float:
    ij = np.floor((xy - fm.origin_xy_m) / fm.cell_m).astype(np.int64)
    if (ij < 0).any() or (ij >= fm.n).any():
        return float("nan")
    return float(fm.elevation_m[ij[0], ij[1]])


def _reachable_cell(fm: Any, nominal: np.ndarray, centre: np.ndarray, radius: float,
                    in_reach: Any, k_l: str, tries: int = 8) -> np.ndarray | None:
    """Return the cell of eq. 5 among the cells of L within the leg's reach, or None."""
    centres = fm.centres_xy_m
    elev = np.where(np.hypot(centres[..., 0] - centre[0], centres[..., 1] - centre[1])
                    <= radius, fm.elevation_m, np.nan)
    dist = np.hypot(centres[..., 0] - nominal[0], centres[..., 1] - nominal[1])
    for _ in range(tries):
        cell = choose(elev, fm.credibility, dist, k_l).cell
        if cell is None:
            return None
        p = np.array([centres[cell][0], centres[cell][1], elev[cell]])
        if in_reach(p):
            return p
        elev[cell] = np.nan
    return None


def _carry_out(walk: ClosedLoopWalk, cfg: Config, policy: Policy, leg: str, t_ns: int,
               d: Decision | None, tolerance_m: float, body_z: float
               ) -> tuple[Any, int, str, int, str]:
    """Return the contact, touch-down time, step kind, decision index and foothold source.

    The source is ``decision`` (the policy's foothold), ``reach`` (the decision was out of the
    leg's reach: the best cell of L within it) or ``gait`` (the walking controller's own
    point: no decision, no step vector yet, or no cell of L within reach).
    """
    true_lift = walk.lift_position(leg, t_ns)
    if d is None or not np.any(d.step_xy_m):
        # No lift-off seen, or a decision without a step vector (a leg's first step: the
        # pipeline has not seen a gait cycle yet): the walking controller makes its own
        # nominal step, the ground expected at the lift height.
        i = LEG_NAMES.index(leg)
        k = walk.legs[i].steps
        step = walk.plan.td_xyz_m[i][k + 1][:2] - walk.plan.lo_xyz_m[i][k][:2]
        lift_bel = true_lift.copy() if d is None else d.lift_m
        nominal = np.array([lift_bel[0] + step[0], lift_bel[1] + step[1], lift_bel[2]])
        target, heights, index = nominal, np.zeros(0), -1 if d is None else d.index
        source = "gait"
    else:
        lift_bel, nominal, index = d.lift_m, d.nominal_m, d.index
        source = "decision"
        fm = d.foot_map
        alg2 = policy.decision == "alg2" and d.chosen_cell is not None
        target = d.chosen_m if alg2 else np.array([nominal[0], nominal[1], lift_bel[2]])
        # The walking controller's workspace: a foothold farther than footholds.workspace_m
        # from the workspace's centre (the leg's nominal foot position at lift-off plus
        # footholds.workspace_ahead of the step, in the robot's belief: the decision's own
        # workspace_xy_m, docs/footholds.md), or one the leg cannot stand on until its next
        # lift-off, cannot be reached; the controller takes the best cell of L (eq. 5)
        # among those it can reach, or else the gait's own point.
        i = LEG_NAMES.index(leg)
        offset = true_lift - lift_bel
        gait_td = walk.plan.td_xyz_m[i][walk.legs[i].steps + 1] - offset
        centre = d.workspace_xy_m if np.isfinite(d.workspace_xy_m).all() else gait_td[:2]
        radius = cfg.footholds.workspace_m or WORKSPACE_M

        def in_reach(p: np.ndarray) -> bool:
            return (float(np.hypot(*(p[:2] - centre[:2]))) <= radius
                    and walk.reachable(leg, p + offset))

        if not in_reach(target):
            walk.out_of_workspace += 1
            best = (_reachable_cell(fm, nominal, centre, radius, in_reach,
                                    policy.k_l or cfg.footholds.k_l) if alg2 else None)
            if best is not None:
                target, source = best, "reach"
            else:
                z = _cell_height(fm, gait_td[:2]) if alg2 else float("nan")
                target = np.array([gait_td[0], gait_td[1],
                                   z if np.isfinite(z) else lift_bel[2]])
                source = "gait"
        heights = (path_heights(fm.elevation_m, fm.origin_xy_m, fm.cell_m, lift_bel, target)
                   if alg2 else np.zeros(0))
    swing = plan_swing(lift_bel, target, heights, cfg.sim.swing_clearance_m)
    # The foot cannot rise higher than the leg folds: keep the apex below the body.
    cap = max(body_z - APEX_BELOW_BODY_M, float(max(lift_bel[2], target[2])) + 0.01)
    if swing.top_z_m > cap:
        swing = SwingPlan(swing.start_m, swing.target_m, cap)
    contact, td_ns = walk.step(leg, t_ns, swing, lift_bel, tolerance_m)
    nominal_true = true_lift + (nominal - lift_bel)
    kind = _step_kind(walk, true_lift, nominal_true, cfg.footholds.cell_m)
    return contact, td_ns, kind, index, source


def run_closed_loop(settings: SimSettings, cfg: Config, rules: RuleSet, policy: Policy, *,
                    tolerance_m: float = 0.02, max_scans: int = MAX_SCANS) -> ClosedLoopResult:
    """Return the closed-loop walk of `settings` under `policy`.

    Raises
    ------
    AigtoolError
        Invalid settings, or a foot the leg cannot reach.
    """
    walk = ClosedLoopWalk(settings, cfg, ranges=policy.ranges)
    fcfg = cfg.footholds if policy.k_l is None else replace(cfg.footholds, k_l=policy.k_l)
    recorder = DecisionRecorder(fcfg)
    cell_model = None if policy.model == "aig" else make_baseline(policy.model)
    pipe = Pipeline(cfg, rules, pose_source=pose_source_for(cfg, []), on_liftoff=recorder,
                    cell_model=cell_model)
    steps: list[StepOutcome] = []
    scans = dict.fromkeys(LEG_NAMES, 0)
    waited = dict.fromkeys(LEG_NAMES, 0)
    lifted: dict[str, int] = {}
    requested: dict[str, bool] = {}
    retries_changed = 0
    unreachable = 0  # requests for squares the head cannot see (behind or under the body)
    last: dict[str, Decision] = {}
    while (ev := walk.next_event()) is not None:
        n0 = len(recorder.decisions)
        pipe.feed(ev.records)
        new = {d.leg: d for d in recorder.decisions[n0:]}
        for leg in ev.legs:
            if not ev.retry:
                scans[leg], waited[leg] = 0, 0
                lifted[leg] = ev.t_ns
                requested[leg] = leg in new and new[leg].scan_request
            elif leg in new and leg in last and last[leg].chosen_cell != new[leg].chosen_cell:
                retries_changed += 1
        pose = pipe.pose
        pose = np.eye(4) if pose is None else pose
        ask, squares = [], []
        for leg in ev.legs:
            d = new.get(leg)
            if not (policy.scans and d is not None and d.scan_request
                    and scans[leg] < max_scans):
                continue
            z = float(np.nanmean(d.foot_map.elevation_m)) if d.n_defined else float(
                d.nominal_m[2])
            sq = ScanSquare(d.nominal_m[:2].copy(), cfg.footholds.map_size_m, z)
            if walk.can_scan(sq, pose):
                ask.append(leg)
                squares.append(sq)
            elif scans[leg] == 0:
                unreachable += 1
        if ask:
            wait = walk.scan(ev.t_ns, tuple(ask), squares, pose)
            for leg in ask:
                scans[leg] += 1
                waited[leg] += wait // len(ask)  # a wait shared by legs is split among them
                last[leg] = new[leg]
        for leg in ev.legs:
            if leg in ask:
                continue
            d = new.get(leg, last.get(leg) if ev.retry else None)
            pose = pipe.pose
            body_z = float(pose[2, 3]) if pose is not None else cfg.robot.body_height_m
            contact, td_ns, kind, index, source = _carry_out(walk, cfg, policy, leg, ev.t_ns, d,
                                                     tolerance_m, body_z)
            steps.append(StepOutcome(len(steps), policy.name, leg, kind, lifted[leg], td_ns,
                                     contact.planned_m, contact.foot_m, contact.dz_m,
                                     contact.outcome, requested[leg], scans[leg],
                                     waited[leg] * 1e-9, index, source))
    pipe.feed(walk.finish())
    sim = _simulation(walk, settings)
    stats = {"policy": policy.name, "steps": len(steps), "decisions": len(recorder.decisions),
             "scan_wait_s": round(walk.scan_time_ns * 1e-9, 3),
             "steps_with_scan": sum(1 for s in steps if s.scans),
             "redecisions_changed": retries_changed,
             "out_of_workspace": walk.out_of_workspace,
             "requests_unreachable": unreachable,
             "steps_with_request": sum(1 for s in steps if s.request),
             "log_s": round((walk.run_end_ns - walk.end_ns) * 1e-9 + settings.duration_s, 3)}
    for name in ("expected", "collision", "stumble", "early"):
        stats[name] = sum(1 for s in steps if s.outcome == name)
    sim.stats.update({"closed_loop": stats})
    return ClosedLoopResult(policy, sim, list(recorder.decisions), steps, stats)


def _simulation(walk: ClosedLoopWalk, settings: SimSettings) -> Simulation:
    tds = sorted(walk.touchdowns, key=lambda x: (x[0], x[1]))
    truth = Truth(body_t_ns=np.concatenate(walk.body_t), body_xyz_m=np.concatenate(walk.body_xyz),
                  body_rpy_rad=np.concatenate(walk.body_rpy),
                  touchdown_t_ns=np.array([x[0] for x in tds], dtype=np.int64),
                  touchdown_leg=tuple(LEG_NAMES[x[1]] for x in tds),
                  touchdown_xyz_m=np.array([x[2] for x in tds]).reshape(-1, 3),
                  walked_m=walk.plan.profile.distance_m)
    survey = make_survey(walk.terrain, settings, walk.rngs["survey"])
    recs = walk.log_records
    stats = {"walked_m": round(truth.walked_m, 6), "records": len(recs),
             "joint_states": int(truth.body_t_ns.shape[0]),
             "touchdowns": int(truth.touchdown_t_ns.shape[0]),
             "survey_points": int(survey.shape[0])}
    return Simulation(settings=settings, terrain=walk.terrain, plan=walk.plan,
                      serial_bytes=bytes(walk.serial), log_records=recs, decoded_records=recs,
                      truth=truth, survey_xyz_m=survey, stats=stats)


def outcomes_csv(steps: Sequence[StepOutcome]) -> bytes:
    """Return outcomes.csv: one row per step (columns :data:`OUTCOME_COLUMNS`)."""
    lines = [",".join(OUTCOME_COLUMNS)]
    for s in steps:
        p, t = s.planned_m, s.true_m
        lines.append(f"{s.index},{s.policy},{s.leg},{s.kind},{s.t_liftoff_ns},{s.t_touchdown_ns},"
                     f"{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{t[0]:.6f},{t[1]:.6f},{t[2]:.6f},"
                     f"{s.dz_m:.6f},{s.outcome},{str(s.request).lower()},{s.scans},{s.scan_s:.3f},{s.decision},"
                     f"{s.foothold}")
    return ("\n".join(lines) + "\n").encode("ascii")


def write_closed_loop(results: Sequence[ClosedLoopResult], out_dir: str | Path,
                      formats: Sequence[str], *, cfg: Config, force: bool = False,
                      write_survey_csv: bool = True) -> dict[str, Any]:
    """Write each policy's log, survey, truth, sim.json and outcomes.csv; return the stats.

    One policy writes into `out_dir` itself, several into one subdirectory each (named by the
    policy). The directory appears complete or not at all
    (:func:`aigtool.report.files.atomic_output_dir`).
    """
    from aigtool.sim.outputs import is_empty_dir, log_file_name, write_all_outputs

    fmts = list(formats)
    for f in fmts:
        log_file_name("x", f)
    final = Path(out_dir)
    if final.exists() and not final.is_dir():
        raise OutputError(f"{final} exists and is not a directory")
    out: dict[str, Any] = {}
    try:
        with atomic_output_dir(final, force or is_empty_dir(final)) as tmp:
            for res in results:
                where = tmp if len(results) == 1 else tmp / res.policy.name
                where.mkdir(exist_ok=True)
                data = outcomes_csv(res.steps)
                (where / "outcomes.csv").write_bytes(data)
                files = {"outcomes.csv": hashlib.sha256(data).hexdigest()}
                write_all_outputs(res.simulation, where, fmts, cfg, write_survey_csv, files)
                out[res.policy.name] = res.stats
    except OSError as exc:
        raise OutputError(f"{final}: cannot write the simulator's outputs: "
                          f"{exc.strerror or exc}") from None
    return out
