"""`aigtool compare LOG --survey FILE`: every cell model on one log, one row per model."""

from __future__ import annotations

from pathlib import Path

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

_PATH = click.Path(dir_okay=False, path_type=Path)


@click.command("compare")
@protects('log', 'survey_path', 'truth_path', 'config_path', 'rules_path')
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--survey", "survey_path", type=click.Path(path_type=Path), required=True,
              help="Surveyed terrain: PLY/PCD/XYZ point cloud or mesh, CSV x,y,z, or LAS/LAZ.")
@click.option("--truth", "truth_path", type=_PATH, default=None,
              help="Simulator truth.csv: the walked corridor for coverage and the frame of a "
                   "leg-odometry log.")
@click.option("--models", "models", default="aig,logodds,vfh,kalman,constant",
              show_default=True, help="Comma list of cell models (docs/models.md).")
@click.option("--passes", type=click.IntRange(min=1, max=50), default=8, show_default=True,
              help="The measurements-needed curve: k = 1..N readings per cell at most.")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              required=True, help="Output directory (one build per model, tables, pictures).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
@config_option
@rules_option
@force_option
@quiet_option(also="line naming the directory written (the table is printed)")
@verbose_option
def command(log: Path, survey_path: Path, truth_path: Path | None, models: str, passes: int,
            out_dir: Path, as_json: bool, config_path: Path | None, rules_path: Path | None,
            force: bool, quiet: bool, verbose: bool) -> None:
    """Build the map of LOG with every model in --models and measure each against --survey.

    The log is decoded once; every model gets the same batches. Per model: elevation MAE,
    RMSE, p95 and max error on classified cells, coverage, unclassified share, false
    obstacles, outlier acceptance, foothold outcomes and time; and the measurements-needed
    curve (error and coverage with at most k readings per cell). Writes DIR/<model>/ (a full
    build), compare.json, compare.csv, compare.png, curve.csv and curve.png. --rules replaces
    the AIG's fuzzy rules (the baselines use none).

    Examples:

    \b
      aigtool compare run.mcap --survey survey.ply --models aig,logodds -o out/cmp
    """
    from aigtool.compare import compare_models
    from aigtool.grid.models import parse_models
    from aigtool.report.compare import format_table
    from aigtool.report.metrics import to_json
    from aigtool.report.survey import read_survey
    from aigtool.rules import load_rules

    parse_models(models)  # before any work
    cfg = resolve_config(config_path, rules_path)
    if out_dir.exists() and not force:
        raise AigtoolError(f"{out_dir} exists; use --force to overwrite")
    with Progress("compare", quiet=quiet, verbose=verbose) as shown:
        shown.stage("reading the survey")
        survey = read_survey(survey_path, sample_spacing_m=cfg.grid.resolution_xy_m / 2.0)
        report = compare_models(log, survey, out_dir, cfg, load_rules(cfg.rules or None),
                                models=models, truth_path=truth_path, force=force,
                                passes=passes, stage=shown.stage, progress=shown.update)
    click.echo(to_json(report) if as_json else format_table(report))
    if not as_json and not quiet:
        click.echo(f"wrote {out_dir}")
