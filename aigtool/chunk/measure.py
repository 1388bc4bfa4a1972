"""The measurements of one segment turned into grid batches, counted per sensor kind.

:class:`Measurements` knows the sensor models of docs/pipeline.md ("Sensor models"): head
ranges from the head kinematics, foot contacts from the soles under the pose, scans, clouds and
ranges from the frames TF knows. Each measurement looks up the pose, joint angles and stance
that came before it in the record order; a reading is either added to the segment's
:class:`aigtool.chunk.batches.Batches` or dropped and counted (:class:`SensorCounts`). A foot
leaving the ground is a :class:`LiftOff`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.chunk.batches import Batches
from aigtool.chunk.columns import HEAD_FRAMES, HeadColumns, RecordColumns
from aigtool.config import LEG_NAMES, Config
from aigtool.grid.fuzzy import SENSOR_IR, SENSOR_LASER, SENSOR_SCANNER
from aigtool.ingest.records import LaserScan, PointCloud, Range, Record
from aigtool.ingest.table import RangeRows, RecordTable
from aigtool.robot import RobotModel
from aigtool.robot.framepose import ChainPose
from aigtool.robot.observe import frame_rays_world, head_rays_world, scan_directions, valid_ranges
from aigtool.robot.posestate import ContactSamples, LegSamples, PoseState, SegmentPoses
from aigtool.robot.tf import TfTree

__all__ = ["LiftOff", "Measurements", "SensorCounts"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass
class SensorCounts:
    """What happened to the readings of one sensor kind."""

    messages: int = 0
    readings: int = 0
    used: int = 0
    dropped_out_of_range: int = 0
    dropped_no_pose: int = 0
    dropped_no_geometry: int = 0
    dropped_tf_gap: int = 0
    dropped_tf_extrapolation: int = 0
    clipped_by_window: int = 0
    cells_updated: int = 0


@dataclass
class LiftOff:
    """A foot leaving the ground: where the footholds stage decides the next step."""

    t_ns: int
    leg: str
    foot_world_m: F64  # (3,) sole position at lift-off
    body_pose: F64  # (4, 4) odom <- base_link


class Measurements:
    """Turns the measurements of each segment into batches; carries the head angles.

    Parameters
    ----------
    cfg : Config
        The configuration (``sensors``, ``pose.body_frame``).
    model : RobotModel
        The head kinematics.
    tf : TfTree
        The sensor mounts.
    counts : dict of str to SensorCounts
        The counts per sensor name, updated in place.
    unmounted_frames : set of str
        Collects the sensor frames TF never connected to the body.
    chain : ChainPose, optional
        With the tf and odometry sources: each reading is placed by world <- its frame at its
        stamp, through the TF chain (docs/frames.md).
    """

    def __init__(self, cfg: Config, model: RobotModel, tf: TfTree,
                 counts: dict[str, SensorCounts], unmounted_frames: set[str],
                 chain: ChainPose | None = None) -> None:
        self.chain = chain
        self.cfg = cfg
        self.model = model
        self.tf = tf
        self.counts = counts
        self.unmounted_frames = unmounted_frames
        self.head: tuple[float, float] | None = None  # the latest (pan, tilt)

    def carry_head(self, head: HeadColumns) -> None:
        """Keep the segment's latest head angles for the next segment."""
        if len(head.seq):
            self.head = (float(head.pan[-1]), float(head.tilt[-1]))

    def head_ranges(self, ranges: RecordColumns, head: HeadColumns, poses: SegmentPoses,
                    batches: Batches) -> None:
        """Add the laser and IR readings of the pan-tilt head (one ray each)."""
        seqs = np.asarray(ranges.seq, dtype=np.int64)
        t_all, r, msg_lo, msg_hi, sensor = head_range_fields(ranges.rec)
        # head angles just before each reading
        h_seq = np.asarray(head.seq, dtype=np.int64)
        j = np.searchsorted(h_seq, seqs, side="left") - 1
        have_head = (j >= 0) | (self.head is not None)
        pan0, tilt0 = self.head if self.head is not None else (0.0, 0.0)
        jj = np.maximum(j, 0)
        pan = np.where(j >= 0, np.asarray(head.pan)[jj] if len(h_seq) else pan0, pan0)
        tilt = np.where(j >= 0, np.asarray(head.tilt)[jj] if len(h_seq) else tilt0, tilt0)
        pose, motion, have_pose = poses.latest(seqs)
        for name, kind in (("laser", SENSOR_LASER), ("ir", SENSOR_IR)):
            sel = sensor == name
            if not sel.any():
                continue
            counts = self.counts[name]
            scfg = getattr(self.cfg.sensors, name)
            n_sel = int(sel.sum())
            counts.messages += n_sel
            counts.readings += n_sel
            # the message's own limits, where it gives them, narrow the configured ones
            lo = np.maximum(scfg.min_range_m, msg_lo)
            hi = np.where(msg_hi > 0, np.minimum(scfg.max_range_m, msg_hi), scfg.max_range_m)
            ok_range = valid_ranges(r, lo, hi)
            counts.dropped_out_of_range += int((sel & ~ok_range).sum())
            counts.dropped_no_geometry += int((sel & ok_range & ~have_head).sum())
            counts.dropped_no_pose += int((sel & ok_range & have_head & ~have_pose).sum())
            use = sel & ok_range & have_head & have_pose
            if not use.any():
                continue
            origins, ends = head_rays_world(pan[use], tilt[use], r[use], pose[use],
                                            self.model.head, name)
            t_use = t_all[use]
            batches.add_rays(seqs[use], np.full(len(t_use), kind), t_use, motion[use], origins,
                             ends, np.ones(len(t_use), dtype=np.int64))

    def foot_contacts(self, contacts: ContactSamples, legs: LegSamples, state: PoseState,
                      poses: SegmentPoses, batches: Batches) -> list[tuple[int, LiftOff]]:
        """Add a batch per force reading in stance; return the lift-offs with their positions.

        `state` gives the stance and soles carried into the segment (not yet updated with it).
        """
        counts = self.counts["foot"]
        ff_seq, ff_leg, stance, ff_t = contacts.seq, contacts.leg, contacts.stance, contacts.t_ns
        n = len(ff_seq)
        counts.messages += n
        prev = state.previous_stance(contacts)  # for lift-off detection
        feet, have_js = state.feet_before(legs, ff_seq)
        sole_b = feet[np.arange(n), ff_leg]
        pose, motion, have_pose = poses.latest(ff_seq)
        sole_w = np.einsum("nij,nj->ni", pose[:, :3, :3], sole_b) + pose[:, :3, 3]
        counts.readings += int(stance.sum())
        counts.dropped_no_geometry += int((stance & ~have_js).sum())
        counts.dropped_no_pose += int((stance & have_js & ~have_pose).sum())
        use = stance & have_js & have_pose
        foot_h = self.cfg.sensors.foot.foot_height_m
        batches.add_feet(ff_seq[use], ff_t[use], sole_w[use], np.full(int(use.sum()), foot_h),
                         motion[use])
        lift = prev & ~stance & have_js & have_pose
        return [(int(ff_seq[i]), LiftOff(int(ff_t[i]), LEG_NAMES[ff_leg[i]], sole_w[i].copy(),
                                         pose[i].copy()))
                for i in np.nonzero(lift)[0].tolist()]

    def frame_readings(self, readings: RecordColumns, poses: SegmentPoses,
                       batches: Batches) -> None:
        """Add the scans, clouds and ranges of frames known to TF (one batch each)."""
        for seq, rec in zip(readings.seq, readings.rec, strict=True):
            self._frame_reading(seq, rec, poses, batches)

    def _frame_reading(self, seq: int, rec: Record, poses: SegmentPoses,
                       batches: Batches) -> None:
        body = self.cfg.pose.body_frame
        if isinstance(rec, Range):
            kind = SENSOR_IR if rec.sensor == "ir" else SENSOR_LASER
            scfg = getattr(self.cfg.sensors, "ir" if rec.sensor == "ir" else "laser")
            directions = np.array([[1.0, 0.0, 0.0]])
            ranges = np.array([rec.range_m])
            # the message's own limits, where it gives them, narrow the configured ones
            lo = max(scfg.min_range_m, rec.min_range_m)
            hi = min(scfg.max_range_m, rec.max_range_m) if rec.max_range_m > 0 else \
                scfg.max_range_m
            name = "ir" if rec.sensor == "ir" else "laser"
        elif isinstance(rec, LaserScan):
            name, kind = "scanner", SENSOR_SCANNER
            ranges = np.asarray(rec.ranges_m, dtype=np.float64)
            directions = scan_directions(rec.angle_min_rad, rec.angle_increment_rad, len(ranges))
            scfg = self.cfg.sensors.scanner
            lo = max(scfg.min_range_m, rec.range_min_m)
            hi = min(scfg.max_range_m, rec.range_max_m) if rec.range_max_m > 0 else \
                scfg.max_range_m
        else:
            assert isinstance(rec, PointCloud)
            name, kind = "scanner", SENSOR_SCANNER
            pts = np.asarray(rec.points_m, dtype=np.float64).reshape(-1, 3)
            ranges = np.linalg.norm(pts, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                directions = pts / ranges[:, None]
            scfg = self.cfg.sensors.scanner
            lo, hi = scfg.min_range_m, scfg.max_range_m
        counts = self.counts[name]
        counts.messages += 1
        counts.readings += len(ranges)
        ok = valid_ranges(ranges, lo, hi)
        counts.dropped_out_of_range += int((~ok).sum())
        if not ok.any():
            return
        if self.chain is not None:
            mount, why = self.chain.world_from(rec.frame_id, rec.t_ns, seq)
        else:
            mount, why = self.tf.lookup(body, rec.frame_id), ""
        if mount is None:
            if why == "tf_gap":
                counts.dropped_tf_gap += int(ok.sum())
            elif why == "tf_extrapolation":
                counts.dropped_tf_extrapolation += int(ok.sum())
            else:
                counts.dropped_no_geometry += int(ok.sum())
                self.unmounted_frames.add(rec.frame_id.lstrip("/"))
            return
        pose, motion, have = poses.latest(np.array([seq], dtype=np.int64))
        if not have[0]:
            counts.dropped_no_pose += int(ok.sum())
            return
        if self.chain is not None:  # `mount` is world <- sensor at the reading's stamp
            pose = np.eye(4)[None]
        origin, ends = frame_rays_world(mount, pose[0], directions[ok], ranges[ok])
        batches.add_rays(np.array([seq]), np.array([kind]), np.array([rec.t_ns]), motion[:1],
                         np.repeat(origin[None], len(ends), 0), ends, np.array([len(ends)]))


def head_range_fields(recs: Sequence[Record]) -> tuple[NDArray[np.int64], F64, F64, F64,
                                                       NDArray[Any]]:
    """Return the time, range, minimum, maximum and head sensor name of each head Range.

    A table of :class:`~aigtool.ingest.table.RangeRows` gives them from its columns (the
    float32 values widened, as the one-by-one decoder's floats are); other records one by one.
    """
    if isinstance(recs, RecordTable):
        groups = recs.groups(np.arange(len(recs)))
        if all(isinstance(g[0], RangeRows) for g in groups):
            n = len(recs)
            t = np.empty(n, dtype=np.int64)
            v = np.empty((n, 4), dtype=np.float64)
            gid = np.empty(n, dtype=np.int64)
            names = []
            for k, (g, at, rows) in enumerate(groups):
                assert isinstance(g, RangeRows)
                t[at] = g.t[rows]
                v[at] = g.values[rows]
                gid[at] = k
                names.append(HEAD_FRAMES.get(g.frame_id.lstrip("/"), g.sensor))
            return t, v[:, 3].copy(), v[:, 1].copy(), v[:, 2].copy(), np.array(names)[gid]
    rs: list[Range] = list(recs)  # type: ignore[arg-type]
    n = len(rs)
    return (np.fromiter((x.t_ns for x in rs), dtype=np.int64, count=n),
            np.fromiter((x.range_m for x in rs), dtype=np.float64, count=n),
            np.fromiter((x.min_range_m for x in rs), dtype=np.float64, count=n),
            np.fromiter((x.max_range_m for x in rs), dtype=np.float64, count=n),
            np.array([HEAD_FRAMES.get(x.frame_id.lstrip("/"), x.sensor) for x in rs]))
