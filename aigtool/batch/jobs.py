"""What a worker runs for one job of ``aigtool batch``, and the record ``--resume`` verifies.

Layout under the batch's output directory DIR (docs/batch.md):

- ``inputs/config-<sha>.toml``, ``inputs/rules-<sha>.rules``: every configuration and rules
  file of the plan, written by the batch before any job (a job reads them by path, and so can
  a person rerunning ``aigtool build --config --rules``);
- ``builds/<id>/``: the job's build directory, exactly what ``aigtool build`` writes;
- ``jobs/<id>.json``: the job's record, written last, atomically: the build summary, the
  metrics, the digest of every file of the build directory, the timings;
- ``jobs/<id>.attempts``: one line per attempt (start time, host, process id);
- ``compare/<id>.json``: the comparison with the job's reference build.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import socket
import time
from pathlib import Path
from typing import Any

from aigtool.batch.plan import Job, build_takes_model

RECORD_FORMAT = 1


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    from aigtool.report.files import write_bytes_atomic

    data = (json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n").encode()
    write_bytes_atomic(path, data, force=True)


def record_path(job: Job, out_dir: Path) -> Path:
    """Return where the record of `job` lives under `out_dir`."""
    return out_dir / "jobs" / f"{job.id}.json"


def attempts_path(job: Job, out_dir: Path) -> Path:
    """Return the file with one line per attempt of `job`."""
    return out_dir / "jobs" / f"{job.id}.attempts"


def compare_path(job: Job, out_dir: Path) -> Path:
    """Return where the comparison of `job` with its reference lives."""
    return out_dir / "compare" / f"{job.id}.json"


def attempts(job: Job, out_dir: Path) -> int:
    """Return how many times `job` was started (0 when never)."""
    try:
        return len(attempts_path(job, out_dir).read_text().splitlines())
    except OSError:
        return 0


def file_digests(directory: Path) -> dict[str, str]:
    """Return the hex SHA-256 of every file of `directory` (relative POSIX path -> digest)."""
    out = {}
    for p in sorted(directory.rglob("*")):
        if p.is_file():
            out[p.relative_to(directory).as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _seed(job: Job) -> None:
    # Whatever draws from the global generators draws the same numbers for the same job,
    # whichever worker runs it and whenever: the seed comes from the job's key.
    import numpy as np

    random.seed(job.seed)
    np.random.seed(job.seed % 2**32)


def _clean(doc: Any) -> Any:
    from aigtool.report.metrics import to_json

    return json.loads(to_json(doc))


def run_job(job: Job, out_dir_text: str) -> dict[str, Any]:
    """Return the record of `job` after running its steps (build, metrics) in this process.

    Raises whatever the build or the metrics raise; Dask retries the task and the batch
    records the last error.
    """
    from aigtool.build import run_build
    from aigtool.config import load_config
    from aigtool.rules import load_rules

    t0 = time.perf_counter()
    out_dir = Path(out_dir_text)
    ap = attempts_path(job, out_dir)
    ap.parent.mkdir(parents=True, exist_ok=True)
    with ap.open("a") as f:
        f.write(f"{time.time():.3f} {socket.gethostname()} {os.getpid()}\n")
    _seed(job)
    cfg = load_config(job.config_file(out_dir))
    cfg.rules = str(job.rules_file(out_dir))
    rules = load_rules(cfg.rules)
    build_dir = job.build_dir(out_dir)
    kwargs: dict[str, Any] = {"model": job.model} if build_takes_model() else {}
    outcome = run_build(Path(job.log.path), build_dir, cfg, rules, force=True,
                        remember=False, **kwargs)
    t_build = time.perf_counter()
    summary = dict(outcome.summary)
    summary.pop("timing", None)
    metrics = None
    if "metrics" in job.steps:
        metrics = _metrics(job, build_dir, cfg)
    t_metrics = time.perf_counter()
    files = file_digests(build_dir)
    t_end = time.perf_counter()  # only the record's own write comes after this
    record = {
        "format": RECORD_FORMAT, "key": job.key, "status": "ok",
        "summary": _clean(summary), "metrics": metrics, "files": files,
        "run": {"build_s": round(t_build - t0, 3),
                "metrics_s": round(t_metrics - t_build, 3) if metrics is not None else None,
                "job_s": round(t_end - t0, 3),
                "worker": f"{socket.gethostname()}:{os.getpid()}"},
    }
    _write_json(record_path(job, out_dir), record)
    return record


def _metrics(job: Job, build_dir: Path, cfg: Any) -> dict[str, Any]:
    from aigtool.report.metrics import compute_metrics
    from aigtool.report.survey import read_survey

    assert job.log.survey is not None
    params = dict(job.metrics)
    survey = read_survey(Path(job.log.survey), sample_spacing_m=cfg.grid.resolution_xy_m / 2.0)
    result = compute_metrics(build_dir, survey, cfg, tolerance_m=params["tolerance_m"],
                             corridor_m=params["corridor_m"],
                             truth_path=None if job.log.truth is None else Path(job.log.truth),
                             align=bool(params["align"]))
    out: dict[str, Any] = _clean(result.report)
    return out


def verified_record(job: Job, out_dir: Path) -> dict[str, Any] | None:
    """Return the record of `job` if its outputs exist and verify, else None.

    Verified: the record is of this job's key, finished, and every file of the build
    directory is there with the digest the record holds (and no other file).
    """
    try:
        record = json.loads(record_path(job, out_dir).read_text())
    except (OSError, ValueError):
        return None
    if (not isinstance(record, dict) or record.get("key") != job.key
            or record.get("status") != "ok" or record.get("format") != RECORD_FORMAT):
        return None
    build_dir = job.build_dir(out_dir)
    files = record.get("files")
    if not isinstance(files, dict) or not files or not build_dir.is_dir():
        return None
    try:
        if file_digests(build_dir) != files:
            return None
    except OSError:
        return None
    return record


def run_compare(job: Job, reference: Job, out_dir_text: str, *_done: Any) -> dict[str, Any]:
    """Return how the map of `job` differs from that of `reference` (``aigtool diff``).

    `_done` are the records of both jobs: passing their futures makes Dask run this after
    them. The result is also written to ``compare/<id>.json``.
    """
    from aigtool.report.diff import diff_files

    out_dir = Path(out_dir_text)
    d = diff_files(reference.build_dir(out_dir), job.build_dir(out_dir))
    m2 = d.map2d
    doc: dict[str, Any] = {"key": job.key, "reference": reference.id, "equal": d.equal,
                           "geometry": "; ".join(d.geometry) or None}
    if m2 is not None:
        doc.update({"cells_compared": m2.n_compared, "cells_differ": m2.n_differ,
                    "cells_height": m2.n_height, "cells_reference_only": m2.n_a_only,
                    "cells_job_only": m2.n_b_only, "max_height_m": m2.max_height_m,
                    "max_cred": m2.max_cred})
    doc = _clean(doc)
    _write_json(compare_path(job, out_dir), doc)
    return doc


def verified_compare(job: Job, out_dir: Path) -> dict[str, Any] | None:
    """Return the stored comparison of `job` when it is of this job and its reference."""
    if job.reference is None:
        return None
    try:
        doc = json.loads(compare_path(job, out_dir).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("key") != job.key \
            or doc.get("reference") != job.reference[:16]:
        return None
    return doc
