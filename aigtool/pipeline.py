"""The one place that wires the stages together: records -> observations -> grid.

`build`, `footholds` and `live` all drive :class:`Pipeline`, so they cannot drift apart. Records
are fed in chunks in the order :func:`order_records` gives; every piece of state (pose, stance,
head angles, IMU attitude, the grid) carries over between chunks, so feeding a log in one chunk
or record by record gives the same map, bit for bit (tested).

Inside a chunk the work is vectorised per record type: every measurement looks up the latest
pose, joint angles and stance that came *before* it in the record order (docs/pipeline.md,
"Record order": time, then sensor kind, then arrival), which is exactly what a record-by-record
loop would see.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.chunk import Batches, LiftOff, Measurements, SegmentColumns, SensorCounts, Splitter
from aigtool.config import LEG_NAMES, Config
from aigtool.fastpath import FEW, batch_table, detect_contacts, foot_batches
from aigtool.grid.basemap import BaseMap
from aigtool.grid.budget import check_window_memory
from aigtool.grid.fuzzy import (
    GainTable,
    RuleSet,
)
from aigtool.grid.globalmap import GlobalMap
from aigtool.grid.integrate import Integrator, integrate_batches
from aigtool.ingest.records import Record, ScanRequest, Transform
from aigtool.ingest.table import of_kinds
from aigtool.jit import start_numba
from aigtool.robot import RobotModel
from aigtool.robot.contact import ContactDetector
from aigtool.robot.framepose import ChainPose, PosePlan, new_buffer
from aigtool.robot.posestate import (
    ContactSamples,
    LegSamples,
    PoseSamples,
    PoseState,
    SegmentPoses,
)
from aigtool.robot.tf import TfTree
from aigtool.robot.tfbuffer import TfBuffer
from aigtool.rules import gain_table
from aigtool.sensors import SENSORS, qualities

F64 = NDArray[np.float64]

SENSOR_NAMES: dict[int, str] = {s.kind: s.name for s in SENSORS}



# ---------------------------------------------------------------- the pipeline

class Pipeline:
    """Records in, a base map, a global map, a trajectory and statistics out.

    The pipeline wires the stages: each segment of records is split into columns per record
    kind (:class:`aigtool.chunk.Splitter`), the pose state gives the body poses
    (:class:`aigtool.robot.posestate.PoseState`), the measurements become batches
    (:class:`aigtool.chunk.Measurements`), and the batches go to the grid between the barriers
    of the record order (docs/pipeline.md, "Batching").

    Parameters
    ----------
    cfg : Config
        The configuration.
    rules : RuleSet
        Parsed fuzzy rules (``aigtool.rules.load_rules``).
    pose_source : {"legs", "tf", "odometry"}
        Where the body pose comes from (see :func:`choose_pose_source`).
    on_liftoff : callable, optional
        Called as ``on_liftoff(pipeline, event)`` at every lift-off, with the map as it stands
        at that moment (the footholds stage).
    cell_model : CellModel, optional
        The cell-update model (:mod:`aigtool.grid.models`, docs/models.md); None = the AIG
        (:class:`~aigtool.grid.integrate.Integrator` with the rules' gain table).
    tf_buffer : TfBuffer, optional
        With the ``tf`` and ``odometry`` sources: the transforms of the whole log
        (:func:`aigtool.robot.framepose.buffer_for`), so that every reading interpolates TF at
        its stamp. Without it the pipeline collects them as records come, and a reading sees
        the transforms before it in the record order (docs/frames.md).
    dry : bool
        Count what the grid would receive, and update no map (``aigtool info``'s prediction of
        a build: the counts are the build's).
    """

    def __init__(self, cfg: Config, rules: RuleSet, *, pose_source: str = "legs",
                 on_liftoff: Callable[[Pipeline, LiftOff], None] | None = None,
                 gains: GainTable | None = None, cell_model: Any = None,
                 tf_buffer: TfBuffer | None = None, dry: bool = False) -> None:
        check_window_memory(cfg.grid)  # before any work: a window the machine cannot hold
        self.dry = dry
        start_numba()  # the kernels' first call without scipy.linalg (aigtool/jit.py)
        self.pose_state = PoseState(pose_source, cfg.pose, cfg.robot.max_speed_mps)
        self.cfg = cfg
        self.rules = rules
        self.pose_source = pose_source
        self.on_liftoff = on_liftoff
        self.cell_model = cell_model
        self.model = RobotModel.from_config(cfg.robot)
        self.gains = gains if gains is not None else gain_table(rules, qualities(cfg))
        self.global_map = GlobalMap(cfg.grid.resolution_xy_m, cfg.grid.global_tile_cells)
        self.base_map: BaseMap | None = None
        self.tf = TfTree()
        self.counts: dict[str, SensorCounts] = {n: SensorCounts() for n in SENSOR_NAMES.values()}
        self.records_seen = 0
        self.first_t_ns: int | None = None
        self.last_t_ns: int | None = None
        self.liftoffs: list[LiftOff] = []
        self.scan_requests: list[ScanRequest] = []
        self.unmounted_frames: set[str] = set()  # sensor frames TF never connected to the body
        # the tf and odometry sources: every sensor placed through the TF chain (docs/frames.md)
        self.chain: ChainPose | None = None
        if pose_source in ("tf", "odometry"):
            self.chain = ChainPose(tf_buffer if tf_buffer is not None else new_buffer(cfg.pose),
                                   cfg.pose, complete=tf_buffer is not None,
                                   odometry=pose_source == "odometry")
        self._position = 0  # records fed so far: the next chunk's first position
        self.pose_plan: PosePlan | None = None  # what chose the source (set by the build)
        self._splitter = Splitter(pose_source, cfg.pose.world_frame, cfg.pose.body_frame,
                                  self.tf, self.chain)
        self._measure = Measurements(cfg, self.model, self.tf, self.counts,
                                     self.unmounted_frames, self.chain)
        foot = cfg.sensors.foot
        self._contacts = ContactDetector(foot.contact_force_n, foot.release_force_n,
                                         foot.debounce_samples, len(LEG_NAMES))
        self._last_cell = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)

    # ------------------------------------------------------------ public

    @property
    def trajectory(self) -> tuple[NDArray[np.int64], F64]:
        """Return the body trajectory: times (N,) int64 ns and positions (N, 3) in the world."""
        return self.pose_state.trajectory

    @property
    def pose(self) -> F64 | None:
        """Return the latest body pose odom <- base_link (4x4), or None before the first one."""
        return self.pose_state.pose

    @property
    def contacts(self) -> ContactDetector:
        """Return the foot contact detector as it stands (to read: feeding changes it)."""
        return self._contacts

    def feed(self, records: Sequence[Record]) -> None:
        """Apply a chunk of records, already in apply order (:mod:`aigtool.ingest.order`)."""
        if not records:
            return
        if self.chain is not None:
            # Every transform is in the buffer with its place in the record order: one segment.
            self.chain.base = self._position
            self.chain.feed(records)
            self._feed_segment(records)
            self._position += len(records)
            return
        # Transforms that change the tree (mounts) split the chunk, so each measurement sees
        # the tree as it stood at its place in the record order.
        start = 0
        for i, rec in list(of_kinds(records, Transform)):
            if not self.pose_state.is_pose_transform(rec.parent, rec.child, rec.static):
                if i > start:
                    self._feed_segment(records[start:i])
                self._apply_transform(rec)
                start = i + 1
        if start < len(records):
            self._feed_segment(records[start:])

    def summary(self) -> dict[str, Any]:
        """Return counts per sensor and the log's time span (JSON-able)."""
        return {
            "records": self.records_seen,
            "pose_source": self.pose_source,
            "first_t_ns": self.first_t_ns,
            "last_t_ns": self.last_t_ns,
            "sensors": {k: asdict(v) for k, v in self.counts.items()},
            "liftoffs": len(self.liftoffs),
        }

    # ------------------------------------------------------------ transforms

    def _apply_transform(self, rec: Transform) -> None:
        self.tf.set(rec.parent, rec.child, rec.translation_m, rec.rotation_xyzw, rec.static)
        self.pose_state.mount_changed(self.tf, rec.child)
        self._note_time(rec.t_ns)
        self.records_seen += 1

    def _note_time(self, t_ns: int) -> None:
        if self.first_t_ns is None or t_ns < self.first_t_ns:
            self.first_t_ns = t_ns
        if self.last_t_ns is None or t_ns > self.last_t_ns:
            self.last_t_ns = t_ns

    # ------------------------------------------------------------ one segment

    def _feed_segment(self, records: Sequence[Record]) -> None:
        cols = self._splitter.split(records)
        self.scan_requests.extend(cols.scan_requests)
        self.records_seen += len(records)
        self._note_time(records[0].t_ns)
        self._note_time(records[-1].t_ns)
        state = self.pose_state
        feet = cols.feet
        contacts = detect_contacts(feet, self._contacts) if len(feet.seq) <= FEW else \
            feet.detect(self._contacts)
        legs = cols.joints.samples(self.model)
        if state.source == "legs" and self.dry:
            # A dry run counts, and a count depends on whether a reading has a pose before it
            # (a joint sample with every leg joint), never on the pose's value: no leg odometry.
            samples = PoseSamples(legs.seq, legs.t_ns,
                                  np.broadcast_to(np.eye(4), (len(legs.seq), 4, 4)))
        elif state.source == "legs":
            samples = state.leg_poses(legs, contacts, cols.imu.samples())
        else:
            samples = self._chain_samples(cols.poses.samples(), records)
        poses = state.advance(samples)
        batches, liftoffs = self._measurements(cols, contacts, legs, poses)
        # carry the state to the next segment
        state.carry_legs(legs, contacts)
        self._measure.carry_head(cols.head)
        if self.dry:
            self._count(batches.table())
        else:
            self._run(batch_table(batches), poses.seq, poses.poses[:, :3, 3], liftoffs)
        state.finish(poses)

    def _chain_samples(self, candidates: PoseSamples, records: Sequence[Record]) -> PoseSamples:
        """Return the body poses of a segment from the TF chain (the tf and odometry sources)."""
        chain = self.chain
        assert chain is not None
        seq, t, poses = chain.body_poses(candidates.seq, candidates.t_ns)
        if self.pose_state.pose is None and not len(seq) and not chain.moves:
            # a chain that never moves (a fixed base): one pose, where it is first known
            first = chain.fixed_pose(records)
            if first is not None:
                seq, t = np.array([first[0]]), np.array([first[1]])
                poses = first[2][None]
        return PoseSamples(seq, t, poses)

    def _measurements(self, cols: SegmentColumns, contacts: ContactSamples, legs: LegSamples,
                      poses: SegmentPoses) -> tuple[Batches, list[tuple[int, LiftOff]]]:
        """Return the segment's measurement batches and its lift-offs (with their positions)."""
        batches = Batches()
        liftoffs: list[tuple[int, LiftOff]] = []
        measure = self._measure
        # -- head range readings (LAURON's laser and IR on the pan-tilt head)
        if cols.head_ranges.seq:
            measure.head_ranges(cols.head_ranges, cols.head, poses, batches)
        # -- foot contacts and lift-offs
        if len(contacts.seq):
            liftoffs = (foot_batches(measure, contacts, legs, self.pose_state, poses, batches)
                        if len(contacts.seq) <= FEW else
                        measure.foot_contacts(contacts, legs, self.pose_state, poses, batches))
        # -- scans, clouds and ranges of frames known to TF
        measure.frame_readings(cols.frame_readings, poses, batches)
        return batches, liftoffs

    # ------------------------------------------------------------ ops -> grid

    def _ensure_map(self, position_m: F64) -> BaseMap:
        if self.base_map is None:
            grid = self.cfg.grid
            occ_min = getattr(self.cell_model, "occ_min", None)
            if occ_min is not None:  # a model with its own surface threshold (docs/models.md)
                grid = replace(grid, occ_min=float(occ_min))
            self.base_map = BaseMap(grid, center_m=position_m,
                                    global_map=self.global_map)
            if self.cell_model is None:
                self.cell_model = Integrator(self.gains)
        return self.base_map

    def _run(self, table: dict[str, Any], pose_seq: NDArray[np.int64], positions: F64,
             liftoffs: list[tuple[int, LiftOff]]) -> None:
        # The batches between two barriers -- a body position that moves the window, or a
        # lift-off, which reads the map -- go to the grid in one compiled call; every update
        # keeps its place in the record order. A position can only move the window when the
        # body has entered another cell, so only those positions are looked at one by one.
        changed = self._cell_changes(positions)
        barriers = sorted([(int(pose_seq[k]), 0, k) for k in changed]
                          + [(seq, 1, i) for i, (seq, _) in enumerate(liftoffs)])
        b_seq = table["seq"]
        # a feed of a few frames: bisect a list rather than call numpy per barrier
        b_list = b_seq.tolist() if len(b_seq) <= FEW else None
        done = 0
        for seq, what, index in barriers:
            upto = bisect_left(b_list, seq) if b_list is not None else \
                int(np.searchsorted(b_seq, seq, side="left"))
            self._flush(table, done, upto)
            done = upto
            if what == 0:
                position = positions[index]
                if self.base_map is None:
                    self._ensure_map(position)
                bmap = self.base_map
                assert bmap is not None
                if bmap.planned_origin(position)[:3] != bmap.origin_index:
                    bmap.move_to(position)
            else:
                event = liftoffs[index][1]
                self.liftoffs.append(event)
                if self.on_liftoff is not None:
                    self.on_liftoff(self, event)
        self._flush(table, done, len(b_seq))

    def _cell_changes(self, positions: F64) -> list[int]:
        """Return the indices of the body positions in another grid cell than the one before.

        A few positions (a feed of a few frames, docs/live.md) are floored one by one in
        Python, with the same float64 division as the vectorised path (same cells, bit for
        bit); many, or any that is not finite, with numpy.
        """
        g = self.cfg.grid
        if len(positions) <= FEW:
            rows = positions.tolist()
            if all(math.isfinite(v) for row in rows for v in row):
                r3 = (float(g.resolution_xy_m), float(g.resolution_xy_m), float(g.resolution_z_m))
                prev = tuple(self._last_cell.tolist())
                changed = []
                for k, row in enumerate(rows):
                    cell = (math.floor(row[0] / r3[0]), math.floor(row[1] / r3[1]),
                            math.floor(row[2] / r3[2]))
                    if cell != prev:
                        changed.append(k)
                    prev = cell
                if rows:
                    self._last_cell = np.array(prev, dtype=np.int64)
                return changed
        res = np.asarray(g.resolution_xy_m, dtype=np.float64)
        res3 = np.array([res, res, g.resolution_z_m])
        cells = np.floor(positions / res3).astype(np.int64) if len(positions) else \
            np.zeros((0, 3), dtype=np.int64)
        prev_cells = np.concatenate([self._last_cell[None], cells[:-1]]) if len(cells) else cells
        if len(cells):
            self._last_cell = cells[-1].copy()
        return np.nonzero((cells != prev_cells).any(axis=1))[0].tolist()

    def _count(self, table: dict[str, Any]) -> None:
        """Count the readings the batches give the grid, as :meth:`_flush` does (a dry run)."""
        kinds = table["kind"]
        used = np.where(table["is_foot"], 1, table["stop"] - table["start"])
        for kind, name in SENSOR_NAMES.items():
            sel = kinds == kind
            if sel.any():
                self.counts[name].used += int(used[sel].sum())

    def _flush(self, table: dict[str, Any], lo: int, hi: int) -> None:
        if hi <= lo:
            return
        bmap = self.base_map
        assert bmap is not None  # a measurement needs a pose, and the first pose made the map
        sl = slice(lo, hi)
        kinds = table["kind"][sl]
        is_foot = table["is_foot"][sl]
        start, stop = table["start"][sl], table["stop"][sl]
        stats = integrate_batches(
            bmap, self.cell_model, is_foot=is_foot, ray_start=start, ray_stop=stop,
            origins_m=table["origins"], ends_m=table["ends"], soles_m=table["sole"][sl],
            foot_height_m=table["height"][sl], kinds=kinds, t_ns=table["t"][sl],
            motion=table["motion"][sl])
        if hi - lo <= FEW:
            # a feed of a few frames: the same integer sums, without numpy calls per sensor
            counts_of = self.counts
            for kind, foot, a, b, (hits, free, clipped) in zip(
                    kinds.tolist(), is_foot.tolist(), start.tolist(), stop.tolist(),
                    stats.tolist(), strict=True):
                name = SENSOR_NAMES.get(kind)
                if name is None:
                    continue
                counts = counts_of[name]
                counts.used += 1 if foot else b - a
                counts.clipped_by_window += clipped
                counts.cells_updated += hits + free
            return
        used = np.where(is_foot, 1, stop - start)
        for kind, name in SENSOR_NAMES.items():
            sel = kinds == kind
            if sel.any():
                counts = self.counts[name]
                counts.used += int(used[sel].sum())
                counts.clipped_by_window += int(stats[sel, 2].sum())
                counts.cells_updated += int(stats[sel, 0].sum() + stats[sel, 1].sum())



def choose_pose_source(requested: str, has_world_tf: bool, has_odometry: bool) -> str:
    """Return the pose source to use: the requested one, or for "auto" TF, odometry, then legs."""
    if requested != "auto":
        return requested
    if has_world_tf:
        return "tf"
    if has_odometry:
        return "odometry"
    return "legs"
