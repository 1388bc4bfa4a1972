"""`aigtool footholds`: the foothold decisions of a build (paper Alg. 2), printed or written."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import click

from aigtool.commands.options import config_option, force_option, protects, resolve_config
from aigtool.config import LEG_NAMES
from aigtool.errors import DecisionsError
from aigtool.report.builddir import DECISIONS_CSV, BuildDir

FORMATS = ("table", "csv", "json")


def parse_legs(text: str) -> tuple[str, ...]:
    """Return the legs of `--leg`: ``all`` or a comma list of LF, LM, LR, RF, RM, RR."""
    if text.strip().lower() == "all":
        return LEG_NAMES
    legs = tuple(p.strip().upper() for p in text.split(","))
    bad = [p for p in legs if p not in LEG_NAMES]
    if bad or not legs:
        raise DecisionsError(f"--leg: unknown leg {', '.join(bad) or repr(text)}; expected all "
                             f"or a comma list of {', '.join(LEG_NAMES)}")
    return tuple(leg for leg in LEG_NAMES if leg in legs)


def parse_step(text: str | None) -> tuple[float, float] | None:
    """Return the `--step DX,DY` pair in metres, or None."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        dx, dy = float(parts[0]), float(parts[1])
    except ValueError:
        raise DecisionsError(f"--step: expected DX,DY in metres, got {text!r}") from None
    if not (abs(dx) < 10 and abs(dy) < 10):
        raise DecisionsError(f"--step: a step must be shorter than 10 m, got {text!r}")
    return dx, dy


def _build_model(build: BuildDir) -> Any:
    """Return the baseline cell model the build's map.aig records (None: the AIG)."""
    from aigtool.grid.models import make_baseline
    from aigtool.report.diff import model_of
    from aigtool.report.files import load_map

    if not build.map_path.is_file():
        return None
    name = model_of(load_map(build.map_path)[1])
    return None if name == "aig" else make_baseline(name)


def _replay(build: BuildDir, cfg: Any, step: tuple[float, float] | None,
            quiet: bool) -> tuple[list[dict[str, Any]], list[Any]]:
    """Return rows and Decisions recomputed by replaying the build's log."""
    from aigtool.build import read_log, run_pipeline
    from aigtool.footholds import DecisionRecorder
    from aigtool.report.decisions import decision_rows
    from aigtool.rules import load_rules

    log_path = build.replay_inputs().log_path
    rules = load_rules(cfg.rules or None)
    try:
        recorder = DecisionRecorder(cfg.footholds, step_body_xy_m=step)
    except ValueError as exc:
        raise DecisionsError(f"footholds options: {exc}") from None
    cell_model = _build_model(build)
    if not quiet:
        click.echo(f"replaying {log_path}", err=True)
    run_pipeline(read_log(log_path, cfg).ordered, cfg, rules, on_liftoff=recorder,
                 cell_model=cell_model)
    return decision_rows(recorder.decisions), recorder.decisions


def _log_words(summary: dict[str, Any]) -> str:
    """Return the build's log name and duration (from its ``summary.json``), or nothing."""
    try:
        log = summary["log"]
        return f"{Path(str(log['path'])).name}, {float(log['duration_s']):.0f} s"
    except (KeyError, TypeError, ValueError):
        return ""


def _plot(bdir: BuildDir, cfg: Any, rows: list[dict[str, Any]], decisions: list[Any],
          plot: int, output: Path, why: str | None, force: bool) -> None:
    """Draw decision `plot`'s foot map to `output` (``--plot N -o FILE``)."""
    from aigtool.report.decisions import load_foot_maps_and_settings, write_decision_png

    match = [r for r in rows if r["index"] == plot]
    if not match and why is not None:
        raise DecisionsError(f"{bdir.path}: {why}")
    if not match:
        raise DecisionsError(f"{bdir.path}: no decision {plot} (there are {len(rows)}, "
                             f"0..{len(rows) - 1})")
    r = match[0]
    # A replay decides with `cfg`; the build's own foot maps were made with the settings
    # footholds.aig records, and are drawn in the world frame its summary names.
    cred_min = cfg.footholds.cred_min
    if decisions:
        fm = decisions[plot].foot_map
        elev, cred, origin, cell_m = fm.elevation_m, fm.credibility, fm.origin_xy_m, fm.cell_m
    else:
        layers, cell_m, settings = load_foot_maps_and_settings(bdir.footholds_path)
        cred_min = float(settings.get("cred_min", cred_min))
        if plot >= layers["footmap/elevation_m"].shape[0]:
            raise DecisionsError(f"{bdir.footholds_path}: no foot map {plot}")
        elev = layers["footmap/elevation_m"][plot]
        cred = layers["footmap/credibility"][plot]
        origin = layers["footmap/origin_xy_m"][plot]
    chosen = None if r["foothold"] == "none" else (r["chosen_x"], r["chosen_y"])
    summary = bdir.summary_if_any() or {}
    write_decision_png(output, elev, cred, origin_xy_m=origin, cell_m=cell_m,
                       nominal_xy_m=(r["nominal_x"], r["nominal_y"]), chosen_xy_m=chosen,
                       title=f"decision {plot}: {r['leg']} at {r['t_ns'] * 1e-9:.3f} s, "
                             f"cred(L) {r['cred_L']:.3f}",
                       cred_min=cred_min,
                       frame=str(summary.get("world_frame", cfg.pose.world_frame)),
                       subtitle=_log_words(summary), force=force)
    click.echo(f"wrote {output}")


@click.command("footholds")
@protects('build', 'config_path')
@click.option("--leg", "leg_text", default="all", show_default=True,
              help="Legs to show: all, or a comma list of LF, LM, LR, RF, RM, RR.")
@click.option("--build", "build", type=click.Path(path_type=Path), default=None,
              help="Build directory (default: the latest build).")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="table", show_default=True,
              help="Output format.")
@click.option("--plot", "plot", type=click.IntRange(min=0), default=None, metavar="N",
              help="Draw decision N (its index column) as a PNG to -o FILE (required).")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write to FILE instead of printing.")
@click.option("--cred-min", type=click.FloatRange(0.0, 1.0), default=None,
              help="Override footholds.cred_min (replays the log).")
@click.option("--size", "size_m", type=click.FloatRange(0.05, 5.0), default=None, metavar="M",
              help="Override footholds.map_size_m, metres (replays the log).")
@click.option("--k-l", "k_l", type=click.Choice(("paper", "edge")), default=None,
              help="Override footholds.k_l (replays the log).")
@click.option("--step", "step_text", default=None, metavar="DX,DY",
              help="Fixed step vector, metres, in the body's heading frame (x forward, y left) "
                   "(replays the log).")
@click.option("--quiet", "-q", is_flag=True, help="No progress note on stderr.")
@config_option
@force_option
def command(leg_text: str, build: Path | None, fmt: str, plot: int | None, output: Path | None,
            cred_min: float | None, size_m: float | None, k_l: str | None,
            step_text: str | None, quiet: bool, config_path: Path | None, force: bool) -> None:
    """Foothold decisions (paper Alg. 2) of a build: one row per step and leg.

    Reads decisions.csv of the build (default: the latest). With --cred-min, --size, --k-l or
    --step, replays the build's log through the pipeline with the changed parameters (pass the
    build's --config too) and reports the recomputed decisions; the build is not changed.

    Examples:

    \b
      aigtool footholds --build out/parcours --leg LF
      aigtool footholds --build out/parcours --plot 3 -o decision-3.png
    """
    from aigtool.report.decisions import (
        decisions_csv,
        decisions_json,
        decisions_table,
        no_decisions_reason,
        read_decisions_csv,
    )
    from aigtool.report.files import write_bytes_atomic

    legs = parse_legs(leg_text)
    step = parse_step(step_text)
    if plot is not None and output is None:
        # Never a picture dropped into the working directory unasked.
        raise click.UsageError("--plot N needs -o FILE (the PNG to write)")
    if plot is not None and fmt != "table":
        raise click.UsageError(f"--format {fmt} does not apply to --plot (a PNG)")
    bdir = BuildDir.find(build).require_summary()
    cfg = resolve_config(config_path)
    overrides: dict[str, Any] = {k: v for k, v in (("cred_min", cred_min), ("map_size_m", size_m),
                                   ("k_l", k_l)) if v is not None}
    cfg.footholds = dataclasses.replace(cfg.footholds, **overrides)
    replay = bool(overrides) or step is not None or not bdir.has(DECISIONS_CSV)
    decisions: list[Any] = []
    if replay:
        rows, decisions = _replay(bdir, cfg, step, quiet)
    else:
        rows = read_decisions_csv(bdir.decisions_path)
    why = None if rows else no_decisions_reason(bdir.summary_if_any())
    if plot is not None and output is not None:  # --plot without -o was refused above
        _plot(bdir, cfg, rows, decisions, plot, output, why, force)
        return
    shown = [r for r in rows if r["leg"] in legs]
    if why is not None and fmt == "table" and output is None:
        # A table without rows would be a bare header: say why there are none, once.
        click.echo(why)
        return
    if why is not None:
        click.echo(f"{bdir.path}: {why}", err=True)
    if fmt == "csv":
        text = decisions_csv(shown)
    elif fmt == "json":
        text = decisions_json(shown, {"build": str(bdir.path), "replayed": replay,
                                      "footholds": dataclasses.asdict(cfg.footholds)})
    else:
        text = decisions_table(shown)
    if output is not None:
        write_bytes_atomic(output, text.encode(), force)
        click.echo(f"wrote {output}")
    else:
        sys.stdout.write(text)
