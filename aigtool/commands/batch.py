"""`aigtool batch PLAN.toml -o DIR`: many logs, configs, rules and models as jobs on Dask."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from aigtool.commands.options import quiet_option, verbose_option
from aigtool.commands.progress import Progress
from aigtool.errors import AigtoolError, OutputError


def _line(event: str, job: Any, row: dict[str, Any]) -> None:
    what = f"{job.id}  {job.log.label}  {job.config.label}  {job.rules.label}  {job.model}"
    if event == "ok":
        click.echo(f"ok      {what}  {row.get('run.job_s') or 0:.1f} s", err=True)
    else:
        click.echo(f"FAILED  {what}  {row.get('error')}", err=True)


def _check_out_dir(out_dir: Path, resume: bool, force: bool) -> None:
    from aigtool.report.files import check_replaceable

    check_replaceable(out_dir, directory=True)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a directory")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (resume or force):
        raise OutputError(f"{out_dir}: exists and is not empty; use --resume to go on with "
                          f"it or --force to run every job again")


@click.command("batch")
@click.argument("plan_path", metavar="PLAN.toml", type=click.Path(dir_okay=False,
                                                                   path_type=Path))
@click.option("-o", "--output", "out_dir", required=True,
              type=click.Path(file_okay=False, path_type=Path),
              help="Output directory: builds/, jobs/, results.parquet, results.csv, "
                   "results.html.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler of an existing cluster, e.g. tcp://host:8786 [default: "
                   "$DASK_SCHEDULER_ADDRESS, else a local cluster].")
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
              help="Worker processes of the local cluster.")
@click.option("--retries", type=click.IntRange(min=0), default=1, show_default=True,
              help="Runs again a job that raises this many times before recording it failed.")
@click.option("--resume", is_flag=True,
              help="Skip the jobs whose outputs exist in DIR and verify.")
@click.option("--force", is_flag=True, help="Run every job again in an existing DIR.")
@quiet_option(also="line per job")
@verbose_option
def command(plan_path: Path, out_dir: Path, scheduler: str | None, workers: int, retries: int,
            resume: bool, force: bool, quiet: bool, verbose: bool) -> None:
    """Run the jobs of PLAN.toml on Dask: one build (and metrics, compare) per job.

    A job is one (log, config, rules, model) of the plan; its build directory is named by the
    content hash of its inputs. Results: one row per job in DIR/results.parquet,
    results.csv and results.html. Exit status 0 when every job is done, 1 when some failed,
    2 when the plan or the cluster is bad. The plan's format: docs/batch.md.

    Examples:

    \b
      aigtool batch plan.toml -o out/batch --workers 2
      aigtool batch plan.toml -o out/batch --resume
    """
    from aigtool.batch.engine import require_dask

    require_dask()
    from aigtool.batch import engine
    from aigtool.batch.plan import load_plan
    from aigtool.batch.results import results_frame, write_results
    from aigtool.report.files import protected_inputs

    plan = load_plan(plan_path)
    with protected_inputs(plan_path, *plan.input_paths()), \
            Progress("batch", quiet=quiet, verbose=verbose) as shown:
        try:
            _check_out_dir(out_dir, resume, force)
        except OutputError as exc:
            raise _Exit2(str(exc)) from None
        shown.stage("starting the cluster")
        with engine.dask_client(scheduler, workers) as client:
            out_dir.mkdir(parents=True, exist_ok=True)
            n = engine.check_workers(client, plan, out_dir.resolve())
            engine.write_inputs(plan, out_dir.resolve())
            shown.stage(f"{len(plan.jobs)} jobs on {n} workers")

            def tick(c: dict[str, int]) -> None:
                shown.update(c["done"] + c["failed"], c["total"],
                             f"{c['done'] + c['failed']}/{c['total']}  done {c['done']}  "
                             f"failed {c['failed']}  running {c['running']}")

            outcome = engine.run_batch(plan, out_dir.resolve(), client, retries=retries,
                                       resume=resume and not force,
                                       report=None if shown.terminal or quiet else _line,
                                       tick=tick if shown.terminal else None)
        shown.stage("writing the results")
        df = results_frame(outcome.rows, plan)
        paths = write_results(out_dir, df, plan, outcome.counts)
    what = ", ".join(f"{v} {k}" for k, v in outcome.counts.items())
    click.echo(f"batch: {len(plan.jobs)} jobs: {what}")
    click.echo("wrote " + ", ".join(str(p) for p in paths))
    if outcome.interrupted:
        click.echo("Interrupted: the finished jobs are kept; --resume goes on.", err=True)
        sys.exit(130)
    sys.exit(1 if outcome.counts["failed"] else 0)


class _Exit2(AigtoolError):
    exit_code = 2
