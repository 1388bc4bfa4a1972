"""`aigtool build LOG`: rebuild the AIG from a log and export the maps."""

from __future__ import annotations

import time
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


def summary_table(summary: dict[str, Any], timing: dict[str, Any] | None = None) -> str:
    """Return the short table printed at the end of a build (`timing`: ``timing.json``)."""
    log, m = summary["log"], summary["map"]
    messages = f"{log['messages']} messages, " if "messages" in log else ""
    lines = [f"log        {log['path']} ({log['format']}, {log['duration_s']:.1f} s, "
             f"{messages}{log['records']} records)"]
    if log.get("records_note"):
        lines.append(f"records    {log['records_note']}")
    lines.append(f"pose       {summary['pose_source']}" + _chain(summary))
    lines += order_lines(log)
    lines.append("sensor     readings      used   out-of-range   no-pose   cells-updated")
    for name, s in summary["sensors"].items():
        if s["readings"]:
            lines.append(f"{name:<10} {s['readings']:>8} {s['used']:>9} "
                         f"{s['dropped_out_of_range']:>14} {s['dropped_no_pose']:>9} "
                         f"{s['cells_updated']:>15}")
    for name, s in summary["sensors"].items():
        tf_drops = [(s.get("dropped_tf_gap", 0), "in a TF gap"),
                    (s.get("dropped_tf_extrapolation", 0), "outside TF's time span"),
                    (s.get("dropped_no_geometry", 0), "without a sensor mount")]
        if any(n for n, _ in tf_drops[:2]):
            lines.append(f"{name:<10} dropped " + ", ".join(f"{n} {why}" for n, why in tf_drops
                                                             if n) + " (docs/frames.md)")
    cm = m["credibility_mean"]
    lines.append(f"map        {m['cells_defined']} cells defined, {m['cells_classified']} "
                 f"classified, mean credibility {cm if cm is None else f'{cm:.3f}'}")
    from aigtool.report.decisions import no_decisions_reason

    why = no_decisions_reason(summary)
    if why is not None:
        lines.append(f"footholds  {why}")
    if timing:
        lines.append(f"time       {timing['wall_time_s']:.2f} s wall, "
                     f"{timing['real_time_factor']}x real time")
    return "\n".join(lines)


def _chain(summary: dict[str, Any]) -> str:
    pose = summary.get("pose")
    return f": {' -> '.join(pose['chain'])}" if pose and pose.get("chain") else ""


def order_lines(log: dict[str, Any]) -> list[str]:
    """Return the lines saying which records were dropped, and why (docs/pipeline.md), and the
    reader's defect notes (docs/formats.md, "Damaged logs")."""
    out = []
    late = log.get("late_records_dropped", 0)
    if late:
        out.append(f"dropped    {late} records: stamped behind records already applied "
                   "(beyond the reorder window; docs/pipeline.md \"Record order\")")
    restarts = log.get("clock_restarts", 0)
    if restarts:
        out.append(f"clock      {restarts} restart(s) of the robot's clock: each starts a new "
                   "segment after the previous one")
    refused = log.get("stamps_refused", 0)
    if refused:
        out.append(f"defects    {refused} records refused: time stamp beyond +-2**62 ns "
                   "(no clock gives it)")
    # What the reader skipped or noticed: damage (offset, bytes, time range lost), repeats.
    out += [f"defects    {note}" for note in log.get("notes", ())]
    return out


@click.command("build")
@protects('log', 'config_path', 'rules_path')
@click.argument("log", type=click.Path(path_type=Path))
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Output directory (default: aigtool-out/<log name>).")
@click.option("--model", "model", default="aig", show_default=True, metavar="NAME",
              help="Cell model: aig, or a baseline to compare with (logodds, vfh, kalman, "
                   "constant; docs/models.md).")
@click.option("--strict", is_flag=True,
              help="Refuse a damaged log whole (cut, bad chunk CRC or compression, repeated "
                   "chunks) instead of reading it up to the damage and reporting what was lost "
                   "(docs/formats.md).")
@config_option
@rules_option
@force_option
@quiet_option
@verbose_option
def command(log: Path, out_dir: Path | None, config_path: Path | None, rules_path: Path | None,
            force: bool, quiet: bool, verbose: bool, model: str, strict: bool) -> None:
    """Rebuild the advanced inference grid from LOG and export its maps.

    LOG is an MCAP file, a ROS 2 bag folder, a ROS 1 bag or a raw serial capture (recognised
    from its content). Writes map.aig, elevation.png, credibility.png, map.ply, elevation.ply,
    decisions.csv, footholds.aig, pyramid.aig, path.csv (the body path), summary.json and
    timing.json into the output directory, which is remembered as the latest build.

    Examples:

    \b
      aigtool build sample_logs/parcours/parcours.mcap -o out/parcours
      aigtool build capture.serial --model logodds -o out/logodds --force
    """
    t_start = time.perf_counter()
    from aigtool.build import default_out_dir, grid_kernels_cold, run_build
    from aigtool.grid.models import check_model
    from aigtool.ingest.log import strict_reading
    from aigtool.rules import load_rules

    check_model(model)

    cfg = resolve_config(config_path, rules_path)
    rules = load_rules(cfg.rules or None)
    target = out_dir if out_dir is not None else default_out_dir(log)
    if not quiet and grid_kernels_cold():
        click.echo("aigtool: compiling the grid kernels (once)", err=True)
    with strict_reading(strict), Progress("build", quiet=quiet, verbose=verbose,
                                          t0=t_start) as shown:
        outcome = run_build(log, target, cfg, rules, force=force, progress=shown.update,
                            stage=shown.stage, t_start=t_start, model=model)
    if not quiet:
        click.echo(summary_table(outcome.summary, outcome.timing))
        click.echo(f"wrote {outcome.out_dir}")
