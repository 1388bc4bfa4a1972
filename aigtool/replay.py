"""Replaying a build's log through the pipeline: the map as it stood, and the body pose over time.

A build keeps its final map only. The exports that show the map growing (``aigtool export
--every``) and the robot moving replay the build's log through the same pipeline and the same
replay loop as ``aigtool build`` (:func:`aigtool.build.read_log`, :class:`aigtool.pipeline.
Pipeline`), feeding it up to each sample time and reading the map and the pose there. Feeding a
log in any chunks gives the same map bit for bit (docs/pipeline.md, "Batching"), so the maps
of a replay are those the build had at those times.

A replay is only faithful with the build's log, config and rules: :func:`replay_problem` checks
them against the build's provenance first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aigtool.build import CHUNK_RECORDS, pose_plan_for, read_log
from aigtool.config import Config
from aigtool.grid.fuzzy import RuleSet
from aigtool.grid.globalmap import combined_raster
from aigtool.ingest.table import record_times
from aigtool.pipeline import Pipeline
from aigtool.report.buildview import BuildView, Map2D, column_max_occupancy, column_occupancy
from aigtool.report.foxglove import PoseTrack

__all__ = ["POSE_HZ", "Replay", "pipeline_map", "replay_log", "replay_problem"]

POSE_HZ = 5.0
"""Rate of the pose samples of a replay (the transforms and the path of the Foxglove export)."""


@dataclass
class Replay:
    """What a replay saw.

    Attributes
    ----------
    snapshots : list of (int, Map2D)
        The 2D map at each snapshot time (ns), in time order.
    poses : PoseTrack
        The body pose (world <- body) at :data:`POSE_HZ`, from the first pose on.
    first_t_ns, last_t_ns : int or None
        The log's time span.
    final_map : Map2D
        The map at the end of the log: the build's own when the replay is faithful (tested).
    """

    snapshots: list[tuple[int, Map2D]]
    poses: PoseTrack
    first_t_ns: int | None
    last_t_ns: int | None
    final_map: Map2D


def replay_problem(view: BuildView, cfg: Config, rules: RuleSet) -> str | None:
    """Return why replaying the build `view` with `cfg` and `rules` would not be faithful.

    None when the build's log exists and its SHA-256, the config's and the rules' equal the
    build's provenance.
    """
    from aigtool.report.provenance import rules_sha256, sha256_file

    log = view.log_path
    if not log.exists():
        return (f"its log {log} (\"log\".\"path\" of summary.json) does not exist; run from the "
                f"directory the build was made in")
    prov = view.provenance
    if prov.get("config_sha256") not in (None, cfg.sha256()):
        return ("it was made with another configuration (config_sha256 of summary.json); pass "
                "the build's --config")
    if prov.get("rules_sha256") not in (None, rules_sha256(rules)):
        return "it was made with other fuzzy rules; pass the build's --rules"
    if prov.get("input_sha256") not in (None, sha256_file(log)):
        return f"its log {log} has changed since the build (input_sha256 of summary.json)"
    return None


def pipeline_map(pipe: Pipeline) -> Map2D:
    """Return the 2D map of the pipeline as it stands (global map + base-map window)."""
    r = combined_raster(pipe.global_map, pipe.base_map)
    shape = (int(r.elevation_m.shape[0]), int(r.elevation_m.shape[1]))
    bm = pipe.base_map
    columns = origin = None
    if bm is not None:
        # The column maxima of the ring buffer's storage, then unrolled in x and y only
        # (BaseMap.window_array unrolls all three axes of the 3D arrays).
        ox, oy, _ = bm.origin_index
        nx, ny, _ = bm.shape
        columns = np.roll(column_max_occupancy(bm.occ, bm.count), (-(ox % nx), -(oy % ny)),
                          axis=(0, 1))
        origin = (ox, oy)
    occ = column_occupancy(columns, origin, r.gx0, r.gy0, shape)
    return Map2D(r.elevation_m, r.credibility, occ, int(r.gx0), int(r.gy0),
                 float(r.resolution_m))


def _sample_times(first: int, last: int, every_s: float) -> tuple[list[int], set[int]]:
    """Return the boundaries to feed up to (pose samples and snapshots) and the snapshot ones."""
    step = int(round(1e9 / POSE_HZ))
    poses = list(range(first, last + 1, step))
    snaps: set[int] = set()
    if every_s > 0:
        every = int(round(every_s * 1e9))
        snaps = set(range(first + every, last, every))
    return sorted(set(poses) | snaps), snaps


def replay_log(log_path: Path, cfg: Config, rules: RuleSet, *, every_s: float,
               progress: Callable[[int, int], None] | None = None) -> Replay:
    """Return the replay of `log_path`: map snapshots every `every_s` seconds and the poses.

    Parameters
    ----------
    log_path : Path
        The build's log.
    cfg, rules
        The build's configuration and rules (see :func:`replay_problem`).
    every_s : float
        Seconds between snapshots after the log's first record; 0 for none. The final map is
        not among them (it is the build's ``map.aig``).
    progress : callable, optional
        Called as ``progress(done, total)`` in records.

    Raises
    ------
    IngestError
        The log cannot be read.
    """
    from aigtool.robot.transforms import matrix_to_quat_xyzw

    ordered = read_log(log_path, cfg).ordered
    plan = pose_plan_for(cfg, ordered, log_path)  # the build's pose, TF interpolated alike
    pipe = Pipeline(cfg, rules, pose_source=plan.source, tf_buffer=plan.buffer)
    times = record_times(ordered)  # a table's without making its records (ingest/table.py)
    snapshots: list[tuple[int, Map2D]] = []
    pose_t: list[int] = []
    pose_m: list[Any] = []
    if len(times):
        bounds, snaps = _sample_times(int(times[0]), int(times[-1]), every_s)
        done = 0
        for b in bounds:
            end = int(np.searchsorted(times, b, side="right"))
            _feed(pipe, ordered, done, end)
            if progress is not None and end > done:
                progress(end, len(ordered))
            done = end
            if b in snaps:
                snapshots.append((b, pipeline_map(pipe)))
            pose = pipe.pose
            if pose is not None:
                pose_t.append(b)
                pose_m.append(pose)
        _feed(pipe, ordered, done, len(ordered))
    mats = np.array(pose_m, dtype=np.float64).reshape(-1, 4, 4)
    track = PoseTrack(np.array(pose_t, dtype=np.int64), mats[:, :3, 3].copy(),
                      matrix_to_quat_xyzw(mats[:, :3, :3]) if len(mats) else np.zeros((0, 4)))
    return Replay(snapshots, track, pipe.first_t_ns, pipe.last_t_ns, pipeline_map(pipe))


def _feed(pipe: Pipeline, ordered: Sequence[Any], start: int, end: int) -> None:
    for lo in range(start, end, CHUNK_RECORDS):
        pipe.feed(ordered[lo:min(end, lo + CHUNK_RECORDS)])
