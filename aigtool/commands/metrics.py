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
              help="Ground-truth trajectory: the simulator's truth.csv, a CSV with a header "
                   "(t_ns or t, x, y, z, optional yaw or qx, qy, qz, qw) or a TUM file (t x y "
                   "z qx qy qz qw). Its path defines the corridor (default: the build's own "
                   "path.csv).")
@click.option("--align", "align", type=click.Choice(("auto", "first", "fit", "none")),
              default="auto", show_default=True,
              help="Put the truth (and the survey with it) into the map's frame: first = its "
                   "first pose onto the build's start, fit = least-squares rigid fit "
                   "(Umeyama, about the vertical) onto the build's path, none = as given, "
                   "auto = first for a leg-odometry build, else none.")
@click.option("--survey-transform", "survey_transform", default=None, metavar="X,Y,Z,YAW|FILE",
              help="Move the survey into the truth's frame (without --truth: the map's) "
                   "first: a translation in metres and a yaw in degrees, or a file holding a "
                   "4x4 rigid matrix.")
@click.option("--decisions", "decisions_path", type=_PATH, default=None,
              help="decisions.csv to judge (default: the build's, if it has one).")
@click.option("--no-align", is_flag=True, help="The same as --align none.")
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
            outcomes: tuple[Path, ...] = (), align: str = "auto",
            survey_transform: str | None = None) -> None:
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
      aigtool metrics --survey scan.las --truth mocap.tum --align fit
    """
    from aigtool.report.builddir import BuildDir
    from aigtool.report.metrics import compute_metrics, format_table, to_json, write_metrics_png
    from aigtool.report.metrics.truth import parse_transform
    from aigtool.report.survey import read_survey

    if no_align and align not in ("auto", "none"):
        raise click.UsageError(f"--no-align contradicts --align {align}")
    align = "none" if no_align else align
    rigid = parse_transform(survey_transform) if survey_transform is not None else None

    cfg = resolve_config(config_path)
    build = BuildDir.find(build_dir)
    if png_path is not None and png_path.exists() and not force:
        # Refuse before the work, not after it.
        raise AigtoolError(f"{png_path} exists; use --force to overwrite")
    survey = read_survey(survey_path, sample_spacing_m=cfg.grid.resolution_xy_m / 2.0)
    result = compute_metrics(build, survey, cfg, tolerance_m=tolerance_m,
                             corridor_m=corridor_m, truth_path=truth_path,
                             decisions_path=decisions_path, align=align,
                             survey_transform=rigid)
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
