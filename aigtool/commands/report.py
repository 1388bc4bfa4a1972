"""`aigtool report BUILD [-o report.html]`: a build as one self-contained HTML page."""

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
    verbose_option,
)
from aigtool.commands.progress import Progress


@dataclass
class _Metrics:
    report: dict[str, Any]
    png: bytes | None


def _metrics(bdir: Path, cfg: Any, survey: Path, truth: Path | None) -> tuple[_Metrics, Any]:
    import tempfile

    from aigtool.report.metrics import compute_metrics, write_metrics_png
    from aigtool.report.survey import read_survey

    result = compute_metrics(bdir, read_survey(survey,
                                               sample_spacing_m=cfg.grid.resolution_xy_m / 2.0),
                             cfg, truth_path=truth)
    with tempfile.TemporaryDirectory(prefix="aigtool-report-") as tmp:
        png = write_metrics_png(Path(tmp) / "metrics.png", result).read_bytes()
    outcomes = None if result.outcomes is None else [str(o) for o in result.outcomes]
    return _Metrics(dict(result.report), png), outcomes


@click.command("report")
@protects("build", "survey_path", "truth_path", "config_path")
@click.argument("build", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The HTML file to write (default: BUILD/report.html).")
@click.option("--survey", "survey_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Surveyed terrain: adds the metrics and the foothold outcomes.")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="With --survey: the simulator's truth.csv (as for metrics).")
@config_option
@force_option
@quiet_option(also="line naming the file written")
@verbose_option
def command(build: Path, output: Path | None, survey_path: Path | None,
            truth_path: Path | None, config_path: Path | None, force: bool, quiet: bool,
            verbose: bool) -> None:
    """Write BUILD as one HTML page: the log, the maps, the footholds, metrics, provenance.

    The page is self-contained (no network, every picture inline), so it can be mailed.
    """
    from aigtool.errors import AigtoolError
    from aigtool.report.buildview import read_build, require_build_dir
    from aigtool.report.files import write_bytes_atomic
    from aigtool.report.html import report_html

    bdir = require_build_dir(build)
    target = output if output is not None else bdir / "report.html"
    if (target.exists() or target.is_symlink()) and not force:
        raise AigtoolError(f"{target} exists; use --force to overwrite")
    if truth_path is not None and survey_path is None:
        raise AigtoolError("--truth goes with --survey")
    cfg = resolve_config(config_path)
    with Progress("report", quiet=quiet, verbose=verbose) as shown:
        shown.stage("reading the build")
        view = read_build(bdir)
        pngs = {n: (bdir / n).read_bytes() for n in ("elevation.png", "credibility.png")
                if (bdir / n).is_file()}
        metrics = outcomes = None
        if survey_path is not None:
            shown.stage("measuring against the survey")
            metrics, outcomes = _metrics(bdir, cfg, survey_path, truth_path)
        shown.stage(f"writing {target.name}")
        page = report_html(view, pngs, metrics=metrics, outcomes=outcomes)
        write_bytes_atomic(target, page.encode("utf-8"), force)
    if not quiet:
        click.echo(f"wrote {target}")
