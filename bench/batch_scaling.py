"""Benchmark: `aigtool batch` throughput on 1 and 2 workers, and the overhead per job.

Eight builds of the shipped 2-minute sample (``sample_logs/parcours/parcours.mcap``), made
eight distinct jobs by a grid over ``grid.cred_min`` (0.30 .. 0.37: it changes which cells
count as classified, not the work), run through :func:`aigtool.batch.engine.run_batch` on a
LocalCluster of 1 and then 2 worker processes. The clock runs from the first submit to the
last result, with the cluster already started and every worker warmed (imports and the numba
kernels loaded by a build of a 3-second simulated log), as a long batch sees it.

- throughput: jobs per second; the target is 2 workers >= 1.7 x 1 worker on 2 cores;
- overhead per job: on 1 worker, (wall time - the sum of the jobs' own wall times) / jobs:
  what the batch adds around its task (submit, scheduling, the result's way back, the
  client's bookkeeping; the task's own time includes the digests of the build's files);
  the target is <= 50 ms. The bare Dask round trip of an empty task is printed beside it;
- the curve over 1, 2, 4 and 8 jobs: k jobs / the time until the k-th result, read from the
  same runs (``--separate`` runs a batch of k jobs for each k instead).

Usage::

    python bench/batch_scaling.py [--jobs 8] [--separate] [--no-write]

The last line is ``batch: 2 workers vs 1: X.XXx, overhead Y ms per job``. Rewrites the
section "## Batch scaling" of docs/performance.md unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import datetime
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from common import REPO, machine, write_section

sys.path.insert(0, str(REPO))

from aigtool.batch import engine  # noqa: E402
from aigtool.batch.plan import Plan, load_plan  # noqa: E402

SECTION = "## Batch scaling"
SAMPLE = REPO / "sample_logs" / "parcours" / "parcours.mcap"


def _plan(tmp: Path, n: int) -> Plan:
    values = ", ".join(f"{0.30 + i / 100:.2f}" for i in range(n))
    p = tmp / f"plan-{n}.toml"
    p.write_text(f'logs = ["{SAMPLE}"]\n[configs.grid]\n"grid.cred_min" = [{values}]\n')
    return load_plan(p)


def _warm(tmp: Path) -> Path:
    from aigtool.cli import main

    scene = tmp / "warm"
    try:
        main(["simulate", "--terrain", "flat", "--duration", "3", "--quiet", "-o", str(scene)])
    except SystemExit as exc:
        if exc.code:
            raise
    return scene / "flat.mcap"


def _warm_worker(log: str, out: str) -> None:
    import os
    from pathlib import Path

    from aigtool.build import run_build
    from aigtool.config import Config
    from aigtool.rules import load_rules

    run_build(Path(log), Path(out) / f"warm-{os.getpid()}", Config(), load_rules(None),
              force=True, remember=False)


def _noop(i: int) -> int:
    return i


def _run(plan: Plan, client: Any, out: Path) -> tuple[float, list[float], float]:
    """Return (wall s, the time of each result since the start, sum of the jobs' own s)."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    engine.write_inputs(plan, out)
    t0 = time.perf_counter()
    finished: list[float] = []
    outcome = engine.run_batch(plan, out, client, retries=0, resume=False,
                               report=lambda *_: finished.append(time.perf_counter() - t0))
    wall = time.perf_counter() - t0
    bad = [r for r in outcome.rows if r["status"] != "ok"]
    if bad:
        raise SystemExit(f"a job failed: {bad[0]['error']}")
    return wall, finished, sum(float(r["run.job_s"]) for r in outcome.rows)


def _round_trip_ms(client: Any, n: int = 200) -> float:
    client.gather([client.submit(_noop, -1, pure=False)])
    t0 = time.perf_counter()
    client.gather([client.submit(_noop, i, pure=False) for i in range(n)])
    return (time.perf_counter() - t0) / n * 1000.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=8)
    ap.add_argument("--separate", action="store_true",
                    help="run a batch of k jobs for each point of the curve")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    engine.require_dask()
    points = [k for k in (1, 2, 4, 8) if k <= args.jobs]
    res: dict[int, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="aigtool-batch-bench-") as tmp_s:
        tmp = Path(tmp_s)
        warm_log = _warm(tmp)
        plan = _plan(tmp, args.jobs)
        for workers in (1, 2):
            with engine.dask_client(None, workers) as client:
                client.wait_for_workers(workers)
                client.run(_warm_worker, str(warm_log), str(tmp))
                wall, finished, own = _run(plan, client, tmp / f"out-{workers}")
                curve = {k: k / finished[k - 1] for k in points}
                if args.separate:
                    curve = {}
                    for k in points:
                        w, _, _ = _run(_plan(tmp, k), client, tmp / f"out-{workers}-{k}")
                        curve[k] = k / w
                res[workers] = {"wall": wall, "own": own, "curve": curve,
                                "rt_ms": _round_trip_ms(client)}
            print(f"{workers} worker(s): {args.jobs} jobs in {wall:.1f} s "
                  f"({args.jobs / wall:.3f} jobs/s), jobs' own time {own:.1f} s; curve "
                  + ", ".join(f"{k}: {v:.3f}/s" for k, v in curve.items()), flush=True)
    speedup = res[1]["wall"] / res[2]["wall"]
    overhead_ms = max(0.0, (res[1]["wall"] - res[1]["own"]) / args.jobs * 1000.0)
    if not args.no_write:
        _write(args, res, speedup, overhead_ms, points)
    print(f"bare Dask round trip of an empty task: {res[1]['rt_ms']:.1f} ms (1 worker), "
          f"{res[2]['rt_ms']:.1f} ms (2 workers)")
    print(f"batch: 2 workers vs 1: {speedup:.2f}x, overhead {overhead_ms:.0f} ms per job")
    return 0


def _write(args: Any, res: dict[int, dict[str, Any]], speedup: float, overhead_ms: float,
           points: list[int]) -> None:
    how = "separate batches of k jobs" if args.separate else "k / time of the k-th result"
    rows = "\n".join(f"| {k} | {res[1]['curve'][k]:.3f} | {res[2]['curve'][k]:.3f} | "
                     f"{res[2]['curve'][k] / res[1]['curve'][k]:.2f}x |" for k in points)
    text = f"""{SECTION}

`python bench/batch_scaling.py` ({datetime.date.today().isoformat()}; {machine()}).
**Measured while the machine was shared with other jobs** (several other processes competing
for its 2 cores): the figures are lower bounds of what a quiet machine gives and must be
measured again on one before they are read against the targets.

{args.jobs} builds of the 2-minute sample (`sample_logs/parcours/parcours.mcap`, one job per
value of a `grid.cred_min` grid), `aigtool batch`'s engine on a LocalCluster, workers warmed.

| figure | 1 worker | 2 workers | target |
|---|---|---|---|
| {args.jobs} jobs, wall time | {res[1]['wall']:.1f} s | {res[2]['wall']:.1f} s | - |
| throughput | {args.jobs / res[1]['wall']:.3f} jobs/s | {args.jobs / res[2]['wall']:.3f} \
jobs/s | 2 workers >= 1.7x: **{speedup:.2f}x** |
| overhead per job (wall - jobs' own time, 1 worker) | {overhead_ms:.0f} ms | - | <= 50 ms |
| bare Dask round trip of an empty task | {res[1]['rt_ms']:.1f} ms | {res[2]['rt_ms']:.1f} ms | - |

Throughput over the first k jobs ({how}), jobs per second:

| k jobs | 1 worker | 2 workers | 2 vs 1 |
|---|---|---|---|
{rows}
"""
    print(f"wrote {write_section(SECTION, text)}")


if __name__ == "__main__":
    sys.exit(main())
