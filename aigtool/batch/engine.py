"""The engine of ``aigtool batch``: a Dask cluster, the worker checks, the jobs streamed through.

Local by default: ``Client()`` on a ``LocalCluster`` of ``--workers`` processes with one
thread each (a build is one busy process). ``--scheduler ADDRESS`` or
``DASK_SCHEDULER_ADDRESS`` connects to an existing cluster instead; the jobs are the same.
Workers read the logs and write the outputs by path, so they need the same paths: checked at
the start (docs/batch.md). Retries are Dask's: a task that raises is run again up to
``--retries`` times, a task whose worker dies is rescheduled by the scheduler.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aigtool import __version__
from aigtool.batch import jobs as batch_jobs
from aigtool.batch.plan import Job, Plan
from aigtool.batch.results import job_row
from aigtool.errors import AigtoolError

INSTALL_HINT = ("aigtool batch needs Dask and pyarrow: pip install 'aigtool[batch]' "
                "(in a checkout: scripts/setup.sh test, or pip install -e '.[batch]')")


class BatchError(AigtoolError):
    """The batch cannot start (no Dask, no scheduler, workers that cannot see the paths)."""

    exit_code = 2


def require_dask() -> None:
    """Raise BatchError with the install line when Dask distributed or pyarrow is missing."""
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        raise BatchError(INSTALL_HINT) from None


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """Yield a Dask client: of the cluster at `scheduler`, else of a new LocalCluster.

    Raises
    ------
    BatchError
        The scheduler cannot be reached within ``distributed.comm.timeouts.connect``.
    """
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if address:
        timeout = dask.config.get("distributed.comm.timeouts.connect")
        try:
            client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise BatchError(f"scheduler {address}: cannot connect within {timeout} "
                             f"({reason})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # A build draws its PNG maps in a child process: the workers must be allowed children.
    # The scheduler's HTTP server (health routes; the dashboard if bokeh is installed) takes
    # a free port: a fixed one would warn whenever another cluster holds it.
    with dask.config.set({"distributed.worker.daemon": False,
                          "distributed.scheduler.work-stealing": True}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.CRITICAL)
    client = Client(cluster, set_as_default=False)
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close()
        with contextlib.suppress(Exception):
            cluster.close()


def _worker_check(paths: list[str], probe: str, out_dir: str) -> dict[str, Any]:
    """Return what one worker sees: missing paths, the probe, its aigtool version."""
    import aigtool

    missing = [p for p in paths if not os.path.exists(p)]
    writable = os.access(out_dir, os.W_OK)
    return {"missing": missing, "probe": os.path.exists(probe), "writable": writable,
            "version": aigtool.__version__}


def check_workers(client: Any, plan: Plan, out_dir: Path) -> int:
    """Return the number of workers after checking that each sees the plan's paths.

    Raises
    ------
    BatchError
        No worker, or a worker that misses a path, does not see `out_dir` (the probe file
        written there), cannot write it, or runs another aigtool version.
    """
    probe = out_dir / f".probe-{uuid.uuid4().hex}"
    probe.write_text("aigtool batch: the workers must see this file\n")
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except (TimeoutError, OSError):
            raise BatchError(f"scheduler {client.scheduler.address}: no worker joined within "
                             f"60 s") from None
        seen = client.run(_worker_check, plan.input_paths(), str(probe), str(out_dir))
    finally:
        probe.unlink(missing_ok=True)
    for worker, info in sorted(seen.items()):
        if info["version"] != __version__:
            raise BatchError(f"worker {worker}: runs aigtool {info['version']}, this is "
                             f"{__version__}; install the same version on every worker")
        if info["missing"]:
            raise BatchError(f"worker {worker}: cannot see {info['missing'][0]} (the workers "
                             f"need the same paths as this machine: a shared file system)")
        if not info["probe"] or not info["writable"]:
            raise BatchError(f"worker {worker}: cannot see or write {out_dir} (the workers "
                             f"need the same paths as this machine: a shared file system)")
    return len(seen)


def write_inputs(plan: Plan, out_dir: Path) -> None:
    """Write every configuration and rules file of the plan under ``out_dir/inputs``."""
    from aigtool.report.files import write_bytes_atomic

    for job in plan.jobs:
        for path, text in ((job.config_file(out_dir), job.config.text),
                           (job.rules_file(out_dir), job.rules.text)):
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                write_bytes_atomic(path, text.encode("utf-8"), force=True)


def _error_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


@dataclass
class BatchOutcome:
    """What a batch did: one row per job in plan order, and the counts."""

    rows: list[dict[str, Any]]
    counts: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False


Report = Callable[[str, Job, dict[str, Any]], None]
"""Called as ``report(event, job, row)`` when a job finishes (event ``ok`` or ``failed``)."""
Tick = Callable[[dict[str, int]], None]
"""Called with the counts (done, failed, running, total) while the batch runs."""


class _Run:
    """The bookkeeping of one batch run: rows, pending futures, counts."""

    def __init__(self, plan: Plan, out_dir: Path, client: Any) -> None:
        self.plan, self.out_dir, self.client = plan, out_dir, client
        self.rows: dict[str, dict[str, Any]] = {}
        self.records: dict[str, dict[str, Any]] = {}
        self.by_key = {j.key: j for j in plan.jobs}
        self.job_of: dict[Any, Job] = {}
        self.compare_of: dict[Any, Job] = {}
        self.compares: dict[str, dict[str, Any]] = {}
        self.done = self.failed = self.skipped = 0

    def row(self, job: Job, status: str, record: dict[str, Any] | None = None,
            error: str | None = None, resumed: bool = False) -> dict[str, Any]:
        r = job_row(job, self.plan, status=status, record=record, error=error,
                    attempts=batch_jobs.attempts(job, self.out_dir), resumed=resumed)
        self.rows[job.key] = r
        return r

    def running(self) -> int:
        pending = {f.key for f in self.job_of if not f.done()}
        if not pending:
            return 0
        try:
            processing = self.client.processing()
            threads = self.client.nthreads()
        except Exception:  # the display only; never let it stop the batch
            return 0
        return sum(min(len(set(keys) & pending), threads.get(w, 1))
                   for w, keys in processing.items())

    def counts(self) -> dict[str, int]:
        return {"done": self.done, "failed": self.failed, "running": self.running(),
                "total": len(self.plan.jobs)}


def run_batch(plan: Plan, out_dir: Path, client: Any, *, retries: int, resume: bool,
              report: Report | None = None, tick: Tick | None = None) -> BatchOutcome:
    """Return the outcome of running every job of `plan` on `client`'s cluster.

    With `resume`, a job whose record and build verify (:func:`jobs.verified_record`) is not
    run again. A job that still raises after `retries` retries is recorded as failed with
    its error line; the others go on. Ctrl-C cancels what has not finished and keeps what
    has (``interrupted``).
    """
    from distributed import as_completed

    run = _Run(plan, out_dir, client)
    futures = []
    for job in plan.jobs:
        record = batch_jobs.verified_record(job, out_dir) if resume else None
        if record is not None:
            run.records[job.key] = record
            run.row(job, "ok", record, resumed=True)
            run.done += 1
            run.skipped += 1
            continue
        f = client.submit(batch_jobs.run_job, job, str(out_dir), key=f"aigtool-job-{job.id}",
                          retries=retries, pure=False)
        run.job_of[f] = job
        futures.append(f)
    futures += _submit_compares(run, resume, retries)
    interrupted = False
    ac = as_completed(futures, loop=client.loop)
    try:
        while not ac.is_empty():
            if tick is not None and not ac.has_ready():
                tick(run.counts())
                time.sleep(0.2)
                continue
            for f in ac.next_batch(block=True):
                _finished(run, f, report)
        if tick is not None:
            tick(run.counts())
    except KeyboardInterrupt:
        interrupted = True
        with contextlib.suppress(Exception):
            client.cancel([f for f in futures if not f.done()], force=True)
    rows = []
    for job in plan.jobs:
        r = run.rows.get(job.key) or run.row(job, "cancelled")
        rows.append(r)
    if "compare" in plan.steps:
        _merge_compares(run, rows)
    counts = {"done": run.done, "failed": run.failed, "resumed": run.skipped,
              "cancelled": len(plan.jobs) - run.done - run.failed}
    return BatchOutcome(rows, counts, interrupted)


def _submit_compares(run: _Run, resume: bool, retries: int) -> list[Any]:
    fut_of = {job.key: f for f, job in run.job_of.items()}
    out = []
    for job in run.plan.jobs:
        if job.reference is None:
            continue
        ref = run.by_key[job.reference]
        if resume and job.key not in fut_of and ref.key not in fut_of:
            stored = batch_jobs.verified_compare(job, run.out_dir)
            if stored is not None:
                run.compares[job.key] = stored
                continue
        deps = [d for d in (fut_of.get(job.key), fut_of.get(ref.key)) if d is not None]
        f = run.client.submit(batch_jobs.run_compare, job, ref, str(run.out_dir), *deps,
                              key=f"aigtool-compare-{job.id}", retries=retries, pure=False)
        run.compare_of[f] = job
        out.append(f)
    return out


def _finished(run: _Run, f: Any, report: Report | None) -> None:
    if f in run.compare_of:
        job = run.compare_of[f]
        run.compares[job.key] = (f.result() if f.status == "finished"
                                 else {"error": _error_line(f.exception())})
        return
    job = run.job_of[f]
    if f.status == "finished":
        record = f.result()
        run.records[job.key] = record
        row = run.row(job, "ok", record)
        run.done += 1
        event = "ok"
    else:
        exc = f.exception() if f.status == "error" else None
        row = run.row(job, "failed", error=_error_line(exc) if exc else f.status)
        run.failed += 1
        event = "failed"
    if report is not None:
        report(event, job, row)


def _merge_compares(run: _Run, rows: list[dict[str, Any]]) -> None:
    for job, row in zip(run.plan.jobs, rows, strict=True):
        if job.reference is None:
            row.update({"compare.reference": job.id, "compare.equal": True})
        else:
            doc = run.compares.get(job.key, {"error": "not run"})
            row.update({f"compare.{k}": v for k, v in doc.items() if k != "key"})
