"""The whole run of `aigtool metrics`: read the inputs, align them, measure, and report."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import Config
from aigtool.errors import MetricsError
from aigtool.report.builddir import BuildDir
from aigtool.report.decisions import no_decisions_reason
from aigtool.report.metrics.footholds import classify_footholds, foothold_metrics
from aigtool.report.metrics.inputs import (
    BuildMap,
    Decisions,
    MapGrid,
    StartPose,
    TruthFeet,
    foot_frame,
    load_build_map,
    path_from_decisions,
    read_decisions,
    read_truth,
    read_truth_feet,
)
from aigtool.report.metrics.maps import map_metrics
from aigtool.report.metrics.sections import (
    DEFAULT_CORRIDOR_M,
    DEFAULT_EDGE_M,
    DEFAULT_OBSTACLE_M,
    DEFAULT_TOLERANCE_M,
    Alignment,
    BuildSection,
    FootholdReport,
    MapFrameFigures,
    MetricsReport,
    NoFootholds,
    ParametersSection,
    SurveySection,
    UpStepFigures,
)
from aigtool.report.metrics.truth import (
    ALIGN_MODES,
    Rigid,
    Trajectory,
    align_first,
    align_fit,
    read_build_path,
    read_trajectory,
)
from aigtool.report.survey import Survey, rasterise_survey

__all__ = ["MetricsResult", "compute_metrics"]

F64 = npt.NDArray[np.float64]


@dataclass
class MetricsResult:
    """What :func:`compute_metrics` measured, and the arrays the PNG is drawn from."""

    report: MetricsReport
    grid: MapGrid
    survey_z_m: F64
    path_xy_m: F64 | None
    decisions: Decisions | None
    outcomes: npt.NDArray[np.str_] | None
    world_frame: str = "odom"


@dataclass
class _Placed:
    """The survey points, the robot path and the true feet, in the map's frame."""

    survey_m: F64
    path_xy_m: F64 | None
    path_source: str | None
    feet: TruthFeet | None
    frame: str
    alignment: Alignment | None = None


def _union(boxes: Sequence[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
            max(b[3] for b in boxes))


def _points_box(xy: F64, res: float, margin_m: float) -> tuple[int, int, int, int] | None:
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) == 0:
        return None
    lo = np.floor((xy.min(axis=0) - margin_m) / res).astype(np.int64)
    hi = np.floor((xy.max(axis=0) + margin_m) / res).astype(np.int64) + 1
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def _start_rigid(start: StartPose) -> Rigid:
    """Return :meth:`StartPose.to_odom` as a rigid transform."""
    rot = Rigid.from_yaw(-start.yaw_rad, np.zeros(3))
    t = -rot.apply(np.array([[start.x_m, start.y_m, start.ground_z_m]]))[0]
    t[2] = -start.ground_z_m
    return Rigid(rot.rotation, t)


def _moved(xy: F64 | None, res: float) -> bool:
    """Return whether a path leaves its first cell (a sensor that never moved has no path)."""
    return xy is not None and len(xy) > 0 and float(np.ptp(xy, axis=0).max()) >= res


def _alignment(mode: str, rigid: Rigid, resid: float | None, n: int | None) -> Alignment:
    return Alignment(mode=mode, yaw_rad=rigid.yaw_rad,
                     translation_m=[float(v) for v in rigid.translation_m],
                     rotation=[[float(v) for v in row] for row in rigid.rotation],
                     residual_rms_m=resid, poses=n)


def _align(traj: Trajectory, mode: str, build_path: tuple[Any, F64] | None,
           start: StartPose | None, world: str) -> tuple[Rigid, str, Alignment]:
    """Return the transform from the truth's frame into the map's, the report's words on it."""
    bt, bp = build_path if build_path is not None else (None, None)
    if mode == "none":
        rigid = Rigid.identity()
        return rigid, f"truth taken as given, in the map's frame {world}", \
            _alignment(mode, rigid, None, None)
    if mode == "first":
        if start is not None:
            # The simulator's truth: the feet standing at the start give the ground's height.
            rigid = _start_rigid(start)
            return rigid, (
                f"truth moved into the map's frame {world} by its first pose ({world} starts "
                f"at the body): start x {start.x_m:.3f} m, y {start.y_m:.3f} m, yaw "
                f"{start.yaw_rad:.4f} rad, ground z {start.ground_z_m:.3f} m"), \
                _alignment(mode, rigid, None, None)
        rigid = align_first(traj, bt, bp)
        return rigid, (f"truth moved into the map's frame {world} by its first pose onto the "
                       f"build's start: {rigid.describe()}"), _alignment(mode, rigid, None, None)
    rigid, resid, n = align_fit(traj, bt, bp)
    return rigid, (f"truth fitted onto the build's path in {world} (least squares, rigid about the "
                   f"vertical, {n} poses): {rigid.describe()}, residual RMS {resid:.3f} m"), \
        _alignment(mode, rigid, resid, n)


def _place(survey: Survey, dec: Decisions | None, truth_path: Path | None, align: str,
           bdir: BuildDir, res: float, survey_tf: Rigid | None, world: str,
           notes: list[str]) -> _Placed:
    """Return the survey, the path and the feet in the map's frame (see compute_metrics)."""
    survey_pts = survey.points_m if survey_tf is None else survey_tf.apply(survey.points_m)
    lead = "" if survey_tf is None else \
        f"survey moved by --survey-transform ({survey_tf.describe()}); "
    pose_source = bdir.pose_source()
    mode = ("first" if pose_source == "legs" else "none") if align == "auto" else align
    build_path = read_build_path(bdir.path_csv)
    if truth_path is not None:
        traj = read_trajectory(truth_path)
        feet, start = None, None
        if traj.kind == "simulator":
            feet = read_truth_feet(truth_path)
            start = read_truth(truth_path)[1]
        rigid, words, alignment = _align(traj, mode, build_path, start, world)
        path_xy = rigid.apply(traj.xyz_m)[:, :2]
        survey_pts = rigid.apply(survey_pts)
        if feet is not None:
            feet = TruthFeet(feet.t_ns, feet.leg, rigid.apply(feet.xyz_m))
        source = f"{truth_path} ({traj.kind}, {len(traj)} poses)"
        return _Placed(survey_pts, path_xy, source, feet, lead + words + "; the survey with it",
                       alignment)
    if align in ("first", "fit"):
        raise MetricsError(f"--align {align} needs --truth (a trajectory to align)")
    frame = lead + f"survey taken as given, in the map's frame {world}"
    if build_path is not None and len(build_path[1]):
        xy = build_path[1][:, :2]
        if _moved(xy, res):
            return _Placed(survey_pts, xy, f"the build's own path ({bdir.path_csv.name})", None,
                           frame)
        notes.append("the build's path does not leave its first cell (a sensor that never "
                     "moved): no corridor, no coverage")
        return _Placed(survey_pts, None, None, None, frame)
    if dec is not None and len(path_from_decisions(dec)):
        return _Placed(survey_pts, path_from_decisions(dec),
                       "estimated from the decisions (mean of the latest nominal footholds)",
                       None, frame)
    notes.append("no robot path (give --truth, or a build with path.csv): no coverage")
    return _Placed(survey_pts, None, None, None, frame)


def _grid(bmap: BuildMap, path_xy: F64 | None, dec: Decisions | None,
          corridor_m: float) -> MapGrid:
    """Return the map on the box ``aigtool build`` draws, grown to the path and the footholds."""
    res = bmap.resolution_m
    default = bmap.raster()
    boxes = [default.box]
    if path_xy is not None:
        pb = _points_box(path_xy, res, corridor_m + res)
        if pb is not None:
            boxes.append(pb)
    if dec is not None:
        for pts in (dec.nominal_m[:, :2], dec.chosen_m[:, :2]):
            pb = _points_box(pts, res, 2 * res)
            if pb is not None:
                boxes.append(pb)
    box = _union(boxes)
    return bmap.raster(box) if box != default.box else default


def _overlap_note(survey_pts: F64, grid: MapGrid, res: float) -> str:
    smin, smax = survey_pts.min(axis=0), survey_pts.max(axis=0)
    x0, y0 = grid.origin_xy_m
    x1 = x0 + grid.elevation_m.shape[0] * res
    y1 = y0 + grid.elevation_m.shape[1] * res
    return (f"the survey (x {smin[0]:.2f}..{smax[0]:.2f} m, y {smin[1]:.2f}.."
            f"{smax[1]:.2f} m) does not overlap the map's classified cells (x "
            f"{x0:.2f}..{x1:.2f} m, y {y0:.2f}..{y1:.2f} m): is it in the map's frame?")


def _footholds(dec: Decisions | None, placed: _Placed, survey_z: F64, grid: MapGrid,
               res: float, tolerance_m: float, edge_m: float, truth_given: bool,
               notes: list[str]
               ) -> tuple[FootholdReport | NoFootholds, npt.NDArray[np.str_] | None]:
    """Return the footholds section of the report and each decision's outcome."""
    if dec is None:
        return NoFootholds(count=0, judged=0, expected=None, collision=None, early=None, none=0,
                           unsurveyed=0, tolerance_m=float(tolerance_m)), None
    ff = None
    if placed.feet is not None and np.isfinite(dec.lift_m).all(axis=1).any():
        ff = foot_frame(dec, placed.feet)
    elif truth_given:
        why = ("the truth lists no foot touch-downs" if placed.feet is None else
               "the decisions carry no lift_* (a build from before they were recorded)")
        notes.append(f"footholds judged in the map frame: {why}")
    report = foothold_metrics(dec, survey_z, grid.gx0, grid.gy0, res, tolerance_m=tolerance_m,
                              edge_m=edge_m, frame=ff)
    outcomes, _ = classify_footholds(dec, survey_z, grid.gx0, grid.gy0, res, tolerance_m,
                                     frame=ff)
    if ff is not None:
        # the same decisions judged at their map coordinates, for comparison
        mf = foothold_metrics(dec, survey_z, grid.gx0, grid.gy0, res, tolerance_m=tolerance_m,
                              edge_m=edge_m)
        up = mf["steps"]["up"]
        report["map_frame"] = MapFrameFigures(
            judged=mf["judged"], expected=mf["expected"], collision=mf["collision"],
            early=mf["early"], expected_n=mf["expected_n"], collision_n=mf["collision_n"],
            early_n=mf["early_n"], mean_dz_m=mf["mean_dz_m"],
            up=UpStepFigures(count=up["count"], expected=up["expected"],
                             collision=up["collision"], early=up["early"]))
    return report, outcomes


def compute_metrics(build: BuildDir | Path, survey: Survey, cfg: Config, *,
                    tolerance_m: float = DEFAULT_TOLERANCE_M,
                    corridor_m: float = DEFAULT_CORRIDOR_M,
                    obstacle_m: float = DEFAULT_OBSTACLE_M, edge_m: float = DEFAULT_EDGE_M,
                    truth_path: Path | None = None,
                    decisions_path: Path | None = None, align: bool | str = "auto",
                    survey_transform: Rigid | None = None) -> MetricsResult:
    """Return every metric of `build` against `survey`.

    Parameters
    ----------
    build : BuildDir or Path
        Output directory of ``aigtool build`` (``map.aig``; ``decisions.csv`` if present).
    survey : Survey
        The surveyed terrain.
    cfg : Config
        Configuration (gain table of the base map; ``grid.cred_min`` if the map lacks it).
    tolerance_m, corridor_m, obstacle_m, edge_m : float
        See docs/metrics.md.
    truth_path : Path, optional
        A truth trajectory (the simulator's ``truth.csv``, a plain CSV or TUM file;
        :func:`~aigtool.report.metrics.truth.read_trajectory`) whose poses give the path for
        coverage; otherwise the build's own ``path.csv``, else the path estimated from the
        decisions (:func:`path_from_decisions`).
    align : str
        ``first``, ``fit``, ``none`` or ``auto`` (docs/metrics.md, "Ground truth"); True means
        ``auto``, False ``none``.
    survey_transform : Rigid, optional
        Moves the survey into the truth's frame (without a truth: into the map's) first.
    decisions_path : Path, optional
        Default the build's ``decisions.csv``; a missing default file means no foothold
        metrics, a missing given one is an error.

    Raises
    ------
    MetricsError, MapFileError
        Missing or malformed inputs, naming the file; a survey that does not overlap the
        map's classified cells (both extents named).
    """
    for name, v in (("tolerance_m", tolerance_m), ("corridor_m", corridor_m),
                    ("obstacle_m", obstacle_m), ("edge_m", edge_m)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    align = ("auto" if align else "none") if isinstance(align, bool) else align
    if align not in ALIGN_MODES:
        raise ValueError(f"align must be one of {', '.join(ALIGN_MODES)}, got {align!r}")
    bdir = build if isinstance(build, BuildDir) else BuildDir(build)
    bmap = load_build_map(bdir, cfg)
    notes: list[str] = []
    dec: Decisions | None = None
    dpath = decisions_path if decisions_path is not None else bdir.decisions_path
    if decisions_path is not None or dpath.exists():
        dec = read_decisions(dpath)
    else:
        notes.append(f"{dpath}: no decisions file, so no foothold metrics")
    if decisions_path is None and (dec is None or not len(dec)):
        why = no_decisions_reason(bdir.summary_if_any())
        if why is not None:
            notes.append(why)
            dec = None
    pose_source = bdir.pose_source()
    placed = _place(survey, dec, truth_path, align, bdir, bmap.resolution_m, survey_transform,
                    cfg.pose.world_frame, notes)
    grid = _grid(bmap, placed.path_xy_m, dec, corridor_m)
    res = bmap.resolution_m
    survey_z = rasterise_survey(placed.survey_m, res, grid.gx0, grid.gy0,
                                *grid.elevation_m.shape)
    maps = map_metrics(grid, survey_z, path_xy_m=placed.path_xy_m, corridor_m=corridor_m,
                       obstacle_m=obstacle_m)
    if maps["cells"]["compared"] == 0:
        # Nothing to compare is no measurement: an error naming both extents.
        raise MetricsError(f"{survey.path}: {_overlap_note(placed.survey_m, grid, res)}")
    footholds, outcomes = _footholds(dec, placed, survey_z, grid, res, tolerance_m, edge_m,
                                     truth_path is not None, notes)
    report = MetricsReport(  # type: ignore[typeddict-item]  # MapReport's keys, then these
        **maps, footholds=footholds,
        survey=SurveySection(path=str(survey.path), kind=survey.kind, units=survey.units,
                             points=int(len(survey.points_m)), points_read=survey.n_read),
        build=BuildSection(path=str(bdir.path), cred_min=grid.cred_min,
                           resolution_m=res,
                           box_cells=[grid.gx0, grid.gy0, *grid.elevation_m.shape],
                           decisions=str(dpath) if dec is not None else None),
        parameters=ParametersSection(tolerance_m=tolerance_m, corridor_m=corridor_m,
                                     obstacle_m=obstacle_m, edge_m=edge_m,
                                     path=placed.path_source, frame=placed.frame,
                                     pose_source=pose_source, align=align,
                                     alignment=placed.alignment),
        notes=notes)
    return MetricsResult(report, grid, survey_z, placed.path_xy_m, dec, outcomes,
                         cfg.pose.world_frame)
