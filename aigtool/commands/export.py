"""`aigtool export BUILD --format foxglove|grid_map`: a build's map where users look at maps.

``foxglove``: an MCAP file Foxglove opens with no plugin (:mod:`aigtool.report.foxglove`);
``grid_map``: ``grid_map_msgs/msg/GridMap`` messages in an MCAP file or a rosbag2 folder, for
RViz (:mod:`aigtool.report.gridmap_msg`). docs/exports.md describes both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from aigtool.commands.options import (
    config_option,
    force_option,
    protects,
    quiet_option,
    resolve_config,
    rules_option,
    verbose_option,
)
from aigtool.commands.progress import Progress
from aigtool.errors import AigtoolError

FORMATS = ("foxglove", "grid_map")
DEFAULT_NAMES = {"foxglove": "foxglove.mcap", "grid_map": "gridmap.mcap"}
GRID_MAP_TOPIC = "/aigtool/grid_map"
MIN_EVERY_S = 0.1


class ExportError(AigtoolError):
    """The export's arguments do not fit together."""


@dataclass(frozen=True)
class Target:
    """Where an export goes: a file (``mcap``) or a rosbag2 folder (``rosbag2``)."""

    path: Path
    kind: str


def parse_format(text: str) -> str:
    """Return the export format of ``--format`` (case-insensitive; ``gridmap`` = ``grid_map``)."""
    fmt = text.strip().lower().replace("-", "_")
    fmt = "grid_map" if fmt == "gridmap" else fmt
    if fmt not in FORMATS:
        raise ExportError(f"--format: unknown format {text!r}; expected one of "
                          f"{', '.join(FORMATS)}")
    return fmt


def resolve_target(fmt: str, build: Path, output: Path | None, force: bool) -> Target:
    """Return the output of the export, refusing an existing one without `force` (before work).

    A ``grid_map`` output whose name does not end in ``.mcap`` is a rosbag2 folder.
    """
    path = output if output is not None else build / DEFAULT_NAMES[fmt]
    kind = "mcap" if path.suffix.lower() == ".mcap" else "rosbag2"
    if fmt == "foxglove" and kind != "mcap":
        raise ExportError(f"{path}: the Foxglove export is an MCAP file; give -o a name ending "
                          f"in .mcap")
    if (path.exists() or path.is_symlink()) and not force:
        raise ExportError(f"{path} exists; use --force to overwrite")
    if kind == "mcap" and path.is_dir():
        raise ExportError(f"{path} is a directory, expected a file path")
    return Target(path, kind)


def _replay(view: Any, cfg: Any, rules: Any, every_s: float, shown: Progress) -> Any:
    """Return the replay of the build's log, or None (with a note) when it is not faithful."""
    from aigtool.replay import replay_log, replay_problem

    problem = replay_problem(view, cfg, rules)
    if problem is not None:
        shown.say(f"note: {view.path}: not replayed: {problem}; exporting the final map "
                  f"without snapshots, path or transforms")
        return None
    shown.stage("replaying the log")
    return replay_log(view.log_path, cfg, rules, every_s=every_s, progress=shown.update)


def _end_time(view: Any, replay: Any) -> int:
    import numpy as np

    if replay is not None and replay.last_t_ns is not None:
        return int(replay.last_t_ns)
    known = view.t_ns[np.isfinite(view.elevation_m)]
    times = [int(known.max())] if known.size else [0]
    times += [int(r["t_ns"]) for r in view.decisions[-1:]]
    return max(times)


def _outcomes(bdir: Path, cfg: Any, survey: Path | None, truth: Path | None) -> Any:
    if survey is None:
        return None
    from aigtool.report.metrics import compute_metrics
    from aigtool.report.survey import read_survey

    result = compute_metrics(bdir, read_survey(survey,
                                               sample_spacing_m=cfg.grid.resolution_xy_m / 2.0),
                             cfg, truth_path=truth)
    return None if result.outcomes is None else [str(o) for o in result.outcomes]


def _foxglove(view: Any, replay: Any, cfg: Any, outcomes: Any, with_log: bool) -> bytes:
    from aigtool.report.foxglove import FoxgloveScene, foxglove_mcap
    from aigtool.report.logmessages import log_messages

    fm = view.foot_maps
    scene = FoxgloveScene(
        final_map=view.map2d(), end_t_ns=_end_time(view, replay),
        world_frame=cfg.pose.world_frame, body_frame=cfg.pose.body_frame,
        snapshots=replay.snapshots if replay is not None else [],
        decisions=view.decisions,
        foot_origins_xy_m=fm["footmap/origin_xy_m"] if fm is not None else None,
        foot_map_side_m=(fm["footmap/elevation_m"].shape[1] * view.foot_cell_m
                         if fm is not None and view.foot_cell_m else None),
        outcomes=outcomes, poses=replay.poses if replay is not None else None,
        path_times_ns=[t for t, _ in replay.snapshots] if replay is not None else [])
    if with_log and not view.log_path.exists():
        raise ExportError(f"--with-log: the build's log {view.log_path} (\"log\".\"path\" of "
                          f"{view.path / 'summary.json'}) does not exist; run from the "
                          f"directory the build was made in")
    log = log_messages(view.log_path, cfg) if with_log else None
    return foxglove_mcap(scene, log)


def _grid_map(view: Any, replay: Any, cfg: Any, target: Target, force: bool) -> None:
    from aigtool.report.files import write_bytes_atomic
    from aigtool.report.gridmap_msg import gridmap_cdr, gridmap_mcap, write_gridmap_rosbag2

    frame = cfg.pose.world_frame
    maps = list(replay.snapshots) if replay is not None else []
    maps.append((_end_time(view, replay), view.map2d()))
    messages = [(t, gridmap_cdr(m, t, frame)) for t, m in maps]
    if target.kind == "mcap":
        write_bytes_atomic(target.path, gridmap_mcap(messages, GRID_MAP_TOPIC), force)
    else:
        write_gridmap_rosbag2(target.path, messages, GRID_MAP_TOPIC, force=force)


@click.command("export")
@protects("build", "config_path", "rules_path", "survey_path", "truth_path")
@click.argument("build", type=click.Path(path_type=Path))
@click.option("--format", "fmt_text", required=True, metavar="FORMAT",
              help="foxglove (an MCAP for Foxglove) or grid_map (grid_map_msgs/GridMap for "
                   "RViz).")
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="Output file (*.mcap) or, for grid_map, a rosbag2 folder (any other name). "
                   "Default: BUILD/foxglove.mcap or BUILD/gridmap.mcap.")
@click.option("--with-log", is_flag=True,
              help="foxglove: copy the build's log into the same file (laser, joints, map "
                   "play together).")
@click.option("--every", "every_s", type=float, default=5.0, show_default=True,
              metavar="SECONDS", help="A map snapshot every SECONDS of the log (replays the "
                                      "log); 0 for the final map only.")
@click.option("--survey", "survey_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="foxglove: colour the footholds by their outcome against "
                                 "this surveyed terrain (see `aigtool metrics`).")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="With --survey: the simulator's truth.csv (as for metrics).")
@config_option
@rules_option
@force_option
@quiet_option(also="summary line")
@verbose_option
def command(build: Path, fmt_text: str, output: Path | None, with_log: bool, every_s: float,
            survey_path: Path | None, truth_path: Path | None, config_path: Path | None,
            rules_path: Path | None, force: bool, quiet: bool, verbose: bool) -> None:
    """Export the map of BUILD for Foxglove or for RViz (grid_map).

    The snapshots, the robot path and its transforms come from replaying the build's log with
    the given --config and --rules; they are left out, with a note, when these are not the
    build's or the log is gone. Nothing is written until the whole export is ready.
    """
    from aigtool.report.buildview import read_build, require_build_dir
    from aigtool.rules import load_rules

    fmt = parse_format(fmt_text)
    if every_s != 0 and not every_s >= MIN_EVERY_S:
        raise ExportError(f"--every: expected 0 or at least {MIN_EVERY_S} s, got {every_s}")
    if fmt != "foxglove" and (with_log or survey_path is not None):
        raise ExportError("--with-log and --survey go with --format foxglove only")
    bdir = require_build_dir(build)
    target = resolve_target(fmt, bdir, output, force)
    cfg = resolve_config(config_path, rules_path)
    rules = load_rules(cfg.rules or None)
    with Progress("export", quiet=quiet, verbose=verbose) as shown:
        shown.stage("reading the build")
        view = read_build(bdir)
        if fmt == "foxglove" and survey_path is not None:
            shown.stage("measuring against the survey")
        outcomes = _outcomes(bdir, cfg, survey_path, truth_path) if fmt == "foxglove" else None
        wants_replay = fmt == "foxglove" or every_s > 0
        replay = _replay(view, cfg, rules, every_s, shown) if wants_replay else None
        shown.stage(f"writing {target.path.name}")
        if fmt == "foxglove":
            from aigtool.report.files import write_bytes_atomic

            write_bytes_atomic(target.path, _foxglove(view, replay, cfg, outcomes, with_log),
                               force)
        else:
            _grid_map(view, replay, cfg, target, force)
    n_snap = len(replay.snapshots) if replay is not None else 0
    if not quiet:
        click.echo(f"{fmt}: final map, {n_snap} snapshot(s), {len(view.decisions)} decision(s)"
                   + (f", {len(replay.poses.t_ns)} pose(s)" if replay is not None
                      and fmt == "foxglove" else "")
                   + (", the log's messages" if with_log else ""))
    click.echo(f"wrote {target.path}")
