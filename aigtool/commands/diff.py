"""`aigtool diff A B`: compare two maps for CI; exit 0 equal, 1 different, 2 error."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from aigtool.commands.options import config_option, protects
from aigtool.config import load_config
from aigtool.errors import AigtoolError

EXIT_EQUAL = 0
EXIT_DIFFERENT = 1
EXIT_ERROR = 2


class DiffError(click.ClickException):
    """An error of `aigtool diff`: printed as one ``Error: ...`` line, exit code 2 (as diff(1))."""

    exit_code = EXIT_ERROR


@click.command("diff")
@protects('a', 'b', 'config_path')
@click.argument("a", type=click.Path(path_type=Path))
@click.argument("b", type=click.Path(path_type=Path))
@click.option("--tol-height", "tol_height_m", type=float, default=None, metavar="M",
              help="Height tolerance in metres [default: config diff.tol_height_m, 0.001].")
@click.option("--tol-cred", "tol_cred", type=float, default=None, metavar="C",
              help="Credibility and occupancy tolerance [default: config diff.tol_cred, "
                   "0.001].")
@click.option("--exact", is_flag=True,
              help="Every layer bit for bit and the meta equal (provenance aside); "
                   "compares count, time and sensor mask too.")
@click.option("--provenance", is_flag=True,
              help="Also compare the provenance (input, config and rules hashes, tool version).")
@click.option("--png", "png_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="FILE", help="Write a picture of where the maps differ.")
@click.option("--force", is_flag=True, help="Overwrite an existing --png file.")
@click.option("--any-model", is_flag=True,
              help="Compare maps of two different cell models (refused otherwise).")
@config_option
def command(a: Path, b: Path, tol_height_m: float | None, tol_cred: float | None, exact: bool,
            provenance: bool, png_path: Path | None, force: bool,
            config_path: Path | None, any_model: bool) -> None:
    """Compare two maps and exit 0 when equal within tolerance, 1 when not, 2 on error.

    A and B are .aig files or build directories of `aigtool build` (their map.aig). The 2D
    combined maps are compared cell by cell (a cell defined in one map only differs), and the 3D
    base maps' occupancy and credibility unless one map has none. Maps of different geometry
    (resolution, window size or position) differ; they are no error. The summary on stdout
    gives the number of differing cells and the largest differences with their world position.
    Wiring it into CI, tolerances and golden maps: docs/ci.md.

    Examples:

    \b
      aigtool diff --exact out/a/map.aig out/b/map.aig
      aigtool diff out/a/map.aig out/b/map.aig --tol-height 0.01 --png diff.png
    """
    from aigtool.report.diff import diff_files, format_summary, write_diff_png

    try:
        cfg = load_config(config_path)
        tolerances = cfg.diff
    except AigtoolError as exc:
        raise DiffError(str(exc)) from None

    if exact and (tol_height_m is not None or tol_cred is not None):
        raise click.UsageError("--exact compares bit for bit; it takes no --tol-height or "
                               "--tol-cred")
    for opt, value in (("--tol-height", tol_height_m), ("--tol-cred", tol_cred)):
        if value is not None and not (value >= 0 and value != float("inf")):
            raise click.BadParameter(f"must be a finite number >= 0, got {value}",
                                     param_hint=opt)
    if png_path is not None and png_path.exists() and not force:
        # Before the comparison: a CI job should learn at once, not after loading two maps.
        raise DiffError(f"{png_path} exists; use --force to overwrite")
    try:
        result = diff_files(a, b,
                            tol_height_m=tolerances.tol_height_m if tol_height_m is None
                            else tol_height_m,
                            tol_cred=tolerances.tol_cred if tol_cred is None else tol_cred,
                            exact=exact, provenance=provenance, any_model=any_model)
        click.echo(format_summary(result))
        if png_path is not None:
            write_diff_png(png_path, result, frame=cfg.pose.world_frame, force=force)
            click.echo(f"wrote {png_path}")
    except AigtoolError as exc:
        raise DiffError(str(exc)) from None
    if not result.equal:
        # SystemExit, not click's Exit: in aigtool.cli.main (standalone_mode=False) click turns
        # Exit into a return value, which `python -m aigtool` would drop (exit 0 for "differ").
        sys.exit(EXIT_DIFFERENT)
