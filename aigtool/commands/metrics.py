"""`aigtool metrics --survey FILE`: a build's map and footholds against surveyed terrain."""

from __future__ import annotations

from pathlib import Path

import click

from aigtool.commands.options import config_option, force_option, protects, resolve_config
from aigtool.errors import AigtoolError

_PATH = click.Path(dir_okay=False, path_type=Path)


@click.command("metrics")
@protects('survey_path', 'build_dir', 'truth_path', 'decisions_path', 'config_path')
@click.option("--survey", "survey_path", type=click.Path(path_type=Path), required=True,
              help="Surveyed terrain: PLY/PCD/XYZ point cloud or mesh, CSV x,y,z, or LAS/LAZ.")
@click.option("--build", "build_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Build directory (default: the latest `aigtool build`).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--tolerance", "tolerance_m", type=click.FloatRange(min=0.0), default=0.02,
              show_default=True, help="Foothold height tolerance for 'as expected', metres.")
@click.option("--corridor", "corridor_m", type=click.FloatRange(min=0.0), default=0.35,
              show_default=True, help="Half-width of the walked corridor for coverage, metres.")
@click.option("--truth", "truth_path", type=_PATH, default=None,
              help="Simulator truth.csv: its body path defines the corridor (default: the "
                   "path estimated from the decisions).")
@click.option("--decisions", "decisions_path", type=_PATH, default=None,
              help="decisions.csv to judge (default: the build's, if it has one).")
@click.option("--no-align", is_flag=True,
              help="Take the survey as given, even when --truth could place it in the frame of a "
                   "leg-odometry build.")
@click.option("--outcomes", "outcomes", type=_PATH, multiple=True,
              help="A closed-loop run's outcomes.csv (repeatable; default: the one beside the "
                   "build's log and its sibling policies, if any): outcomes per policy and step "
                   "kind, and the map lift over blind.")
@click.option("--png", "png_path", type=_PATH, default=None,
              help="Write the error map with the foothold outcomes to this PNG.")
@config_option
@force_option
def command(survey_path: Path, build_dir: Path | None, as_json: bool, tolerance_m: float,
            corridor_m: float, truth_path: Path | None, decisions_path: Path | None,
            png_path: Path | None, no_align: bool, config_path: Path | None, force: bool,
            outcomes: tuple[Path, ...] = ()) -> None:
    """Measure a build's map and foothold decisions against a surveyed terrain.

    Map: elevation MAE, RMSE and 95th percentile over classified cells, coverage of the walked
    corridor, unclassified fraction, false-obstacle rate, error against credibility. Footholds
    (the build's decisions.csv): as expected, collision and early positive, per leg, with the
    distance to the nearest edge and the share of scan requests. Definitions: docs/metrics.md.
    Nothing is written unless --png is given (an existing file only with --force).

    Examples:

    \b
      aigtool metrics --survey sample_logs/parcours/survey.ply --build out/parcours
      aigtool metrics --survey survey.ply --truth truth.csv --json
    """
    from aigtool.report.builddir import BuildDir
    from aigtool.report.metrics import compute_metrics, format_table, to_json, write_metrics_png
    from aigtool.report.survey import read_survey

    cfg = resolve_config(config_path)
    build = BuildDir.find(build_dir)
    if png_path is not None and png_path.exists() and not force:
        # Refuse before the work, not after it.
        raise AigtoolError(f"{png_path} exists; use --force to overwrite")
    survey = read_survey(survey_path, sample_spacing_m=cfg.grid.resolution_xy_m / 2.0)
    result = compute_metrics(build, survey, cfg, tolerance_m=tolerance_m,
                             corridor_m=corridor_m, truth_path=truth_path,
                             decisions_path=decisions_path, align=not no_align)
    if png_path is not None:
        write_metrics_png(png_path, result, force=force)
    from aigtool.report.outcomes import find_outcomes, outcome_report, outcome_table

    paths = list(outcomes) or find_outcomes(build_dir)
    closed = outcome_report(paths) if paths else None
    if as_json:
        click.echo(to_json(dict(result.report, closed_loop=closed) if closed else result.report))
    else:
        click.echo(format_table(result.report))
        if closed:
            click.echo(outcome_table(closed))
        if png_path is not None:
            click.echo(f"wrote {png_path}")
