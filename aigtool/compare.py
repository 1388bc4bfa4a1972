"""`aigtool compare`: every cell model on the same log, measured against the same survey.

The log is decoded once (:func:`aigtool.build.read_log`); the pipeline then runs once per
model over the same records, so every model receives the same batches (the pose, the
batching and the window moves do not depend on the map). Each model's build is written like
``aigtool build --model NAME`` into ``DIR/<model>/`` and measured with the metrics of
``aigtool metrics`` (:func:`aigtool.report.metrics.compute_metrics`). The measurements-needed
curve replays the recorded batches with at most k readings ending in each column (k = 1..N)
and measures each map again (docs/models.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.build import no_stage, read_log, run_pipeline, write_build
from aigtool.config import Config
from aigtool.errors import AigtoolError
from aigtool.footholds import DecisionRecorder
from aigtool.grid.basemap import BaseMap
from aigtool.grid.batches import Batches
from aigtool.grid.fuzzy import RuleSet
from aigtool.grid.globalmap import GlobalMap, combined_raster
from aigtool.grid.integrate import Integrator
from aigtool.grid.models import make_baseline, parse_models
from aigtool.report.metrics import MapGrid, MetricsResult, compute_metrics, map_metrics
from aigtool.report.survey import Survey
from aigtool.rules import gain_table

__all__ = ["CompareError", "ModelRun", "OUTLIER_M", "compare_models", "compare_report",
           "curve_point", "replay"]

OUTLIER_M = 0.05
"""A reading ending farther than this above or below the surveyed height of its cell is an
outlier (for the outlier acceptance)."""


class CompareError(AigtoolError):
    """An input of `aigtool compare` does not allow a comparison (one line, exit 1)."""


class _Recording:
    """A cell model wrapped to time its updates and, optionally, keep the batches it gets."""

    def __init__(self, inner: Any, record: bool) -> None:
        self.inner = inner
        self.name = inner.name
        self.occ_min = getattr(inner, "occ_min", None)
        self.record = record
        self.ops: list[tuple[tuple[int, int, int], Batches]] = []
        self.seconds = 0.0
        self.rays = 0

    def params(self) -> dict[str, Any]:
        return dict(self.inner.params())

    def integrate(self, cells: npt.NDArray[Any], window: Any, batches: Batches
                  ) -> npt.NDArray[np.int64]:
        if self.record:
            self.ops.append((tuple(window.origin_index), batches))  # type: ignore[arg-type]
        self.rays += int(batches.ends_m.shape[0])
        t = time.perf_counter()
        out = self.inner.integrate(cells, window, batches)
        self.seconds += time.perf_counter() - t
        return np.asarray(out)


@dataclass
class ModelRun:
    """One model's build and measurements."""

    name: str
    params: dict[str, Any]
    result: MetricsResult
    pipeline_s: float
    update_s: float
    outlier_acceptance: float | None = None
    outlier_only_cells: int = 0
    curve: list[dict[str, Any]] = field(default_factory=list)
    scans_to_target: int | None = None


def _make_model(name: str, gains: Any) -> Any:
    return Integrator(gains) if name == "aig" else make_baseline(name)


def compare_models(log_path: Path, survey: Survey, out_dir: Path, cfg: Config, rules: RuleSet,
                   *, models: str, truth_path: Path | None, force: bool, passes: int = 8,
                   target_mae_m: float = 0.01, target_coverage: float = 0.8,
                   corridor_m: float = 0.35, stage: Callable[[str], None] | None = None,
                   progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Return the comparison report of every model of `models` (a comma list) on `log_path`.

    Writes into `out_dir`, atomically (on an error nothing is left): ``<model>/`` (the build
    of each model), compare.json, compare.csv, compare.png (elevation and credibility side by
    side), curve.csv and curve.png (the measurements-needed curve). `stage` is called as
    ``stage(name)`` when a stage starts and `progress` as ``progress(done, total)`` in records
    while a model maps (the command's progress display).

    Raises
    ------
    UnknownModelError
        `models` is empty or names an unknown model.
    MetricsError
        The survey does not overlap the map (both extents named).
    IngestError, OutputError
        The log cannot be read, or `out_dir` exists without `force`.
    """
    from aigtool.report.files import atomic_output_dir, protected_inputs
    from aigtool.report.provenance import provenance

    names = parse_models(models)
    if passes < 1:
        raise CompareError(f"--passes must be at least 1, got {passes}")
    s = cfg.sensors
    gains = gain_table(rules, [s.laser.quality, s.ir.quality, s.foot.quality, s.scanner.quality])
    runs: list[ModelRun] = []
    with protected_inputs(log_path, cfg.rules or None, survey.path, truth_path), \
            atomic_output_dir(out_dir, force) as tmp:
        announce = stage if stage is not None else no_stage
        announce("reading the log")
        log = read_log(log_path, cfg)  # the one decoding of the log
        prov = provenance(log_path, cfg, rules)
        ops: list[tuple[tuple[int, int, int], Batches]] = []
        for i, name in enumerate(names):
            rec = _Recording(_make_model(name, gains), record=i == 0)
            recorder = DecisionRecorder(cfg.footholds)
            announce(f"mapping with {name}")
            t0 = time.perf_counter()
            pipe = run_pipeline(log.ordered, cfg, rules, on_liftoff=recorder, cell_model=rec,
                                progress=progress)
            pipeline_s = time.perf_counter() - t0
            write_build(tmp / name, pipe, recorder, log_path=log_path, log_format=log.format,
                        defects=log.defects, late=log.late, prov=prov, force=False, t0=t0)
            # A survey that does not overlap the map is a MetricsError naming both extents.
            result = compute_metrics(tmp / name, survey, cfg, truth_path=truth_path,
                                     corridor_m=corridor_m)
            if i == 0:
                ops = rec.ops
            runs.append(ModelRun(name, rec.params(), result, pipeline_s, rec.seconds))
        announce("the measurements-needed curves")
        for run in runs:
            _outliers(run, ops)
            run.curve = [curve_point(ops, cfg.grid, _make_model(run.name, gains), k, run.result,
                                     corridor_m) for k in range(1, passes + 1)]
            run.scans_to_target = next(
                (p["k"] for p in run.curve if p["elevation_mae_m"] is not None
                 and p["elevation_mae_m"] <= target_mae_m and p["coverage"] is not None
                 and p["coverage"] >= target_coverage), None)
        report = compare_report(runs, log_path=log_path, survey=survey, target_mae_m=target_mae_m,
                                target_coverage=target_coverage, passes=passes)
        announce("writing the outputs")
        _write_outputs(tmp, report, runs, cfg)
    return report


def compare_report(runs: list[ModelRun], *, log_path: Path, survey: Survey,
                   target_mae_m: float, target_coverage: float, passes: int) -> dict[str, Any]:
    """Return the JSON-able report: ``{"models": {NAME: {...}}, ...}`` (docs/models.md)."""
    from aigtool.report.metrics import to_json

    models: dict[str, Any] = {}
    for run in runs:
        r = run.result.report
        f = r["footholds"]
        models[run.name] = {
            "elevation_mae_m": r["elevation_mae_m"], "elevation_rmse_m": r["elevation_rmse_m"],
            "elevation_p95_m": r["elevation_p95_m"],
            "elevation_max_abs_m": r["elevation_max_abs_m"], "coverage": r["coverage"],
            "unclassified_fraction": r["unclassified_fraction"],
            "false_obstacle_rate": r["false_obstacle_rate"],
            "outlier_acceptance": run.outlier_acceptance,
            "outlier_only_cells": run.outlier_only_cells,
            "footholds_judged": f.get("judged"), "footholds_expected": f.get("expected"),
            "footholds_collision": f.get("collision"), "footholds_early": f.get("early"),
            "scans_to_target": run.scans_to_target, "pipeline_s": round(run.pipeline_s, 3),
            "update_s": round(run.update_s, 3), "params": run.params, "curve": run.curve,
            "cells": r["cells"]}
    import json

    return json.loads(to_json({
        "models": models, "log": str(log_path), "survey": str(survey.path),
        "outlier_m": OUTLIER_M,
        "target": {"mae_m": target_mae_m, "coverage": target_coverage, "passes": passes},
        "notes": sorted({n for run in runs for n in run.result.report["notes"]})}))


def _write_outputs(tmp: Path, report: dict[str, Any], runs: list[ModelRun], cfg: Config) -> None:
    from aigtool.report import compare as out
    from aigtool.report.metrics import load_build_map, to_json

    (tmp / "compare.json").write_text(to_json(report) + "\n", encoding="utf-8")
    (tmp / "compare.csv").write_bytes(out.table_csv(report))
    (tmp / "curve.csv").write_bytes(out.curve_csv(report))
    boxes = [run.result.grid.box for run in runs]
    box = (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
           max(b[3] for b in boxes))
    rasters = {}
    for run in runs:
        g = load_build_map(tmp / run.name, cfg).raster(box)
        rasters[run.name] = (g.elevation_m, g.credibility)
    g0 = runs[0].result.grid
    out.side_by_side_png(tmp / "compare.png", rasters,
                         origin_xy_m=(box[0] * g0.resolution_m, box[1] * g0.resolution_m),
                         resolution_m=g0.resolution_m, cred_min=g0.cred_min)
    out.curve_png(tmp / "curve.png", report)


def _box_columns(ends: npt.NDArray[np.float64], grid: MapGrid
                 ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """Return the flat raster index of each ray end in `grid`'s box and whether it is inside."""
    res = grid.resolution_m
    ix = np.floor(ends[:, 0] / res).astype(np.int64) - grid.gx0
    iy = np.floor(ends[:, 1] / res).astype(np.int64) - grid.gy0
    bx, by = grid.elevation_m.shape
    inside = (ix >= 0) & (ix < bx) & (iy >= 0) & (iy < by)
    return np.where(inside, ix * by + iy, 0), inside


def _outliers(run: ModelRun, ops: list[tuple[tuple[int, int, int], Batches]]) -> None:
    """Set the share of the columns only outliers hit that `run`'s map classifies."""
    grid, survey = run.result.grid, run.result.survey_z_m
    ends = [b.ends_m for _, b in ops if b.ends_m.size]
    if not ends:
        return
    pts = np.concatenate(ends)
    flat, inside = _box_columns(pts, grid)
    flat, pts = flat[inside], pts[inside]
    ref = survey.reshape(-1)[flat]
    ok = np.isfinite(ref)
    flat, pts, ref = flat[ok], pts[ok], ref[ok]
    outlier = np.abs(pts[:, 2] - ref) > OUTLIER_M
    n = grid.elevation_m.size
    hits = np.bincount(flat, minlength=n)
    bad = np.bincount(flat[outlier], minlength=n)
    only = (hits > 0) & (bad == hits)
    run.outlier_only_cells = int(only.sum())
    if only.any():
        run.outlier_acceptance = float(grid.classified.reshape(-1)[only].mean())


@numba.njit(cache=True)
def _cap(is_foot, start, stop, ends, counts, gx0, gy0, rxy, k, keep):  # type: ignore[no-untyped-def]
    """Mark the rays to keep so that at most k batches end a reading in each column."""
    stamp = np.full(counts.shape, -1, dtype=np.int64)
    for i in range(is_foot.shape[0]):
        if is_foot[i]:
            continue
        for r in range(start[i], stop[i]):
            gx = int(np.floor(ends[r, 0] / rxy)) - gx0
            gy = int(np.floor(ends[r, 1] / rxy)) - gy0
            c = counts[gx, gy] - (1 if stamp[gx, gy] == i else 0)
            if c < k:
                keep[r] = True
                if stamp[gx, gy] != i:
                    stamp[gx, gy] = i
                    counts[gx, gy] += 1
    return 0


def _capped(b: Batches, counts: npt.NDArray[np.int64], gx0: int, gy0: int, rxy: float,
            k: int) -> Batches:
    keep = np.zeros(b.ends_m.shape[0], dtype=np.bool_)
    _cap(b.is_foot, b.ray_start, b.ray_stop, b.ends_m, counts, gx0, gy0, rxy, k, keep)
    csum = np.concatenate([[0], np.cumsum(keep)])
    rays = ~b.is_foot
    start = np.where(rays, csum[b.ray_start], 0)
    stop = np.where(rays, csum[b.ray_stop], 0)
    return Batches.of(is_foot=b.is_foot, ray_start=start, ray_stop=stop,
                      origins_m=b.origins_m[keep], ends_m=b.ends_m[keep], soles_m=b.soles_m,
                      foot_height_m=b.foot_height_m, kinds=b.kinds, t_ns=b.t_ns,
                      motion=b.motion)


def _position_for(origin: tuple[int, int, int], bmap: BaseMap) -> tuple[float, float, float]:
    """Return a body position for which ``bmap.move_to`` sets the window origin `origin`."""
    (rx, ry, rz), (nx, ny, _) = bmap.resolution_m, bmap.shape
    anchor = origin[2] + bmap.z_below_cells
    return ((origin[0] + nx // 2 + 0.5) * rx, (origin[1] + ny // 2 + 0.5) * ry,
            (anchor + 0.5) * rz)


def replay(ops: list[tuple[tuple[int, int, int], Batches]], grid_cfg: Any, model: Any,
           cap: int | None = None) -> tuple[GlobalMap, BaseMap | None]:
    """Return the maps of `model` after the recorded batches (each column capped at `cap`)."""
    occ_min = getattr(model, "occ_min", None)
    grid = grid_cfg if occ_min is None else replace(grid_cfg, occ_min=float(occ_min))
    gmap = GlobalMap(grid.resolution_xy_m, grid.global_tile_cells)
    bmap: BaseMap | None = None
    counts = np.zeros((0, 0), dtype=np.int64)
    gx0 = gy0 = 0
    rxy = float(grid.resolution_xy_m)
    if cap is not None:
        ends = [b.ends_m for _, b in ops if b.ends_m.size]
        if ends:
            e = np.concatenate(ends)
            lo = np.floor(e[:, :2].min(axis=0) / rxy).astype(np.int64)
            hi = np.floor(e[:, :2].max(axis=0) / rxy).astype(np.int64)
            gx0, gy0 = int(lo[0]), int(lo[1])
            counts = np.zeros((int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1), dtype=np.int64)
    for origin, batches in ops:
        if bmap is None:
            bmap = BaseMap(grid, global_map=gmap)
            bmap.move_to(_position_for(origin, bmap))
        if bmap.origin_index != origin:
            bmap.move_to(_position_for(origin, bmap))
        b = batches if cap is None else _capped(batches, counts, gx0, gy0, rxy, cap)
        model.integrate(bmap.blocks, bmap.window, b)
    return gmap, bmap


def curve_point(ops: list[tuple[tuple[int, int, int], Batches]], grid_cfg: Any, model: Any,
                k: int, result: MetricsResult, corridor_m: float) -> dict[str, Any]:
    """Return MAE, p95 and coverage of `model` with at most `k` readings ending per column."""
    gmap, bmap = replay(ops, grid_cfg, model, cap=k)
    g = result.grid
    r = combined_raster(gmap, bmap, box=g.box)
    grid = MapGrid(np.asarray(r.elevation_m, dtype=np.float64),
                   np.asarray(r.credibility, dtype=np.float64), g.gx0, g.gy0, g.resolution_m,
                   g.cred_min)
    m = map_metrics(grid, result.survey_z_m, path_xy_m=result.path_xy_m, corridor_m=corridor_m)
    return {"k": k, "elevation_mae_m": m["elevation_mae_m"],
            "elevation_p95_m": m["elevation_p95_m"], "coverage": m["coverage"],
            "false_obstacle_rate": m["false_obstacle_rate"]}
