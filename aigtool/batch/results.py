"""The results table of ``aigtool batch``: one row per job, as Parquet, CSV and HTML.

Columns (docs/batch.md): the job (``job``, ``log``, ``config``, ``rules``, ``model``,
``seed``, ``status``, ``error``), the grid and sweep parameters (``config.<key>``,
``rules.<key>``), the build summary (``build.*``), the metrics (``metrics.*``), the
comparison (``compare.*``), and how the job ran (``run.*``: wall times, worker, attempts,
resumed). Every column but ``run.*`` is a function of the job's inputs alone.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from aigtool.batch.plan import Job, Plan

FIRST = ["job", "log", "config", "rules", "model", "seed", "status", "error"]
DROP = {"build.log.path", "build.provenance", "metrics.build.path",
        "metrics.build.decisions", "metrics.survey.path", "metrics.parameters.path"}
"""Paths that name where this batch's files lie, not what they hold (the ``log`` column and
the plan have them)."""
SUMMARY_COLUMNS = ["job", "log", "config", "rules", "model", "status",
                   "metrics.elevation_mae_m", "metrics.coverage",
                   "metrics.unclassified_fraction", "metrics.footholds.expected",
                   "metrics.footholds.collision", "metrics.footholds.early",
                   "build.map.cells_classified", "compare.cells_differ", "run.job_s", "error"]


def flatten(doc: Any, prefix: str) -> dict[str, Any]:
    """Return `doc` as dotted keys; lists become JSON text, so each value fits one cell."""
    out: dict[str, Any] = {}
    if isinstance(doc, Mapping):
        for k, v in doc.items():
            key = f"{prefix}.{k}"
            if any(key == d or key.startswith(d + ".") for d in DROP):
                continue
            out.update(flatten(v, key))
    elif isinstance(doc, (list, tuple)):
        out[prefix] = json.dumps(doc, sort_keys=True)
    else:
        out[prefix] = doc
    return out


def job_row(job: Job, plan: Plan, *, status: str, record: Mapping[str, Any] | None = None,
            error: str | None = None, compare: Mapping[str, Any] | None = None,
            attempts: int = 0, resumed: bool = False) -> dict[str, Any]:
    """Return the row of `job`: its identity, parameters, summary, metrics and run figures."""
    row: dict[str, Any] = {"job": job.id, "log": job.log.label, "config": job.config.label,
                           "rules": job.rules.label, "model": job.model, "seed": job.seed,
                           "status": status, "error": error}
    for k, v in job.config.params:
        row[f"config.{k}"] = v
    for k, v in job.rules.params:
        row[f"rules.{k}"] = json.dumps(v) if isinstance(v, list) else v
    if record is not None:
        row.update(flatten(record.get("summary") or {}, "build"))
        if record.get("metrics") is not None:
            row.update(flatten(record["metrics"], "metrics"))
    if compare is not None:
        row.update(flatten({k: v for k, v in compare.items() if k != "key"}, "compare"))
    run = dict(record.get("run") or {}) if record is not None else {}
    row.update({f"run.{k}": run.get(k) for k in ("build_s", "metrics_s", "job_s", "worker")})
    row["run.attempts"] = attempts
    row["run.resumed"] = resumed
    return row


def _order(columns: Sequence[str], plan: Plan) -> list[str]:
    rest = [c for c in columns if c not in FIRST and c not in plan.param_keys]
    groups = [sorted(c for c in rest if c.startswith(p)) for p in ("build.", "metrics.",
                                                                   "compare.")]
    run = [c for c in rest if c.startswith("run.")]
    return [*FIRST, *plan.param_keys, *(c for g in groups for c in g), *run]


def _column(values: list[Any]) -> Any:
    """Return `values` as a pandas Series of one type whatever the other rows hold."""
    import pandas as pd

    vals = [v for v in values if v is not None and v == v]
    if vals and all(isinstance(v, bool) for v in vals):
        return pd.Series(values, dtype="boolean")
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return pd.Series(values, dtype="Int64")
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pd.Series([None if v is None else float(v) for v in values], dtype="float64")
    return pd.Series([None if v is None or v != v else str(v) for v in values], dtype=object)


def results_frame(rows: Sequence[Mapping[str, Any]], plan: Plan) -> Any:
    """Return the rows as a pandas DataFrame in plan order, columns in a fixed order.

    Each column has one type (nullable integers, floats, booleans or text) whichever jobs
    failed, so the same jobs give the same table in any plan.
    """
    import pandas as pd

    columns: dict[str, None] = dict.fromkeys(FIRST)
    for r in rows:
        columns.update(dict.fromkeys(r))
    order = _order(list(columns), plan)
    return pd.DataFrame({c: _column([r.get(c) for r in rows]) for c in order})


def write_results(out_dir: Path, df: Any, plan: Plan, counts: Mapping[str, int]) -> list[Path]:
    """Write ``results.parquet``, ``results.csv`` and ``results.html``; return their paths."""
    import io

    from aigtool.report.files import write_bytes_atomic

    buf = io.BytesIO()
    df.to_parquet(buf, index=False, engine="pyarrow")
    paths = [out_dir / "results.parquet", out_dir / "results.csv", out_dir / "results.html"]
    write_bytes_atomic(paths[0], buf.getvalue(), force=True)
    write_bytes_atomic(paths[1], df.to_csv(index=False, lineterminator="\n").encode(),
                       force=True)
    write_bytes_atomic(paths[2], summary_html(df, plan, counts).encode(), force=True)
    return paths


def summary_html(df: Any, plan: Plan, counts: Mapping[str, int]) -> str:
    """Return a plain HTML page with the main columns of the results table."""
    cols = [c for c in [*SUMMARY_COLUMNS[:5], *plan.param_keys, *SUMMARY_COLUMNS[5:]]
            if c in df.columns]
    table = df[cols].to_html(index=False, na_rep="-", escape=True, float_format="{:.4g}".format,
                             border=0, classes="results")
    what = ", ".join(f"{v} {k}" for k, v in counts.items())
    return (
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>aigtool batch: "
        f"{html.escape(plan.path.name)}</title>\n<style>body{{font-family:sans-serif}}"
        "table.results{border-collapse:collapse}table.results td,table.results th"
        "{padding:2px 8px;border-bottom:1px solid #ccc;text-align:right}</style></head>\n"
        f"<body><h1>aigtool batch: {html.escape(plan.path.name)}</h1>\n"
        f"<p>{len(df)} jobs: {html.escape(what)}. Every column is in results.csv and "
        "results.parquet; definitions in docs/batch.md and docs/metrics.md.</p>\n"
        f"{table}\n</body></html>\n")
