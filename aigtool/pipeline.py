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

import heapq
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from operator import attrgetter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES, Config
from aigtool.grid.basemap import BaseMap
from aigtool.grid.fuzzy import (
    SENSOR_FOOT,
    SENSOR_IR,
    SENSOR_LASER,
    SENSOR_SCANNER,
    GainTable,
    RuleSet,
)
from aigtool.grid.globalmap import GlobalMap
from aigtool.grid.integrate import Integrator, integrate_batches
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    LaserScan,
    Odometry,
    PointCloud,
    Range,
    Record,
    ScanRequest,
    Transform,
    kind_order,
)
from aigtool.robot import RobotModel
from aigtool.robot.kinematics import LEG_JOINT_NAMES
from aigtool.robot.observe import (
    frame_rays_world,
    head_rays_world,
    motion_status,
    scan_directions,
    speed_mps,
    valid_ranges,
)
from aigtool.robot.pose import ImuAttitude, LegOdometry, RestDetector
from aigtool.robot.tf import TfTree
from aigtool.robot.transforms import pose_from_quat
from aigtool.rules import gain_table

F64 = NDArray[np.float64]

SENSOR_NAMES: dict[int, str] = {SENSOR_LASER: "laser", SENSOR_IR: "ir", SENSOR_FOOT: "foot",
                                SENSOR_SCANNER: "scanner"}
HEAD_FRAMES = {"laser_link": "laser", "ir_link": "ir"}
REORDER_WINDOW_NS = 1_000_000_000
"""A record more than this far behind the newest one seen is dropped as late (counted)."""


# ---------------------------------------------------------------- record order

class RecordOrder:
    """The release rule of :func:`order_records`, one record at a time (for a live stream).

    :meth:`push` takes a record as it arrives, with an optional `tag` that comes back with it
    (a live session passes the arrival time); :meth:`ready` returns the records that can no
    longer be preceded by one still to come, in apply order; :meth:`drain` returns the rest at
    the end of the stream. ``late`` counts the records dropped for arriving too late.
    """

    def __init__(self, window_ns: int = REORDER_WINDOW_NS) -> None:
        if window_ns < 0:
            raise ValueError(f"window_ns must be >= 0, got {window_ns}")
        self.window_ns = window_ns
        self.late = 0
        self._heap: list[tuple[int, int, int, Record, Any]] = []
        self._newest: int | None = None
        self._released: tuple[int, int] | None = None
        self._arrival = 0

    def push(self, rec: Record, tag: Any = None) -> None:
        """Take the next record of the stream; drop it (counted) if it comes too late."""
        arrival = self._arrival
        self._arrival += 1
        t, kind = rec.t_ns, kind_order(rec)
        if self._released is not None and (t, kind) < self._released:
            self.late += 1
            return
        heapq.heappush(self._heap, (t, kind, arrival, rec, tag))
        if self._newest is None or t > self._newest:
            self._newest = t

    def ready(self) -> list[tuple[Record, Any]]:
        """Return the records (with their tags) that are due, in apply order."""
        out: list[tuple[Record, Any]] = []
        heap = self._heap
        if self._newest is None:
            return out
        limit = self._newest - self.window_ns
        while heap and heap[0][0] < limit:
            t, kind, _, rec, tag = heapq.heappop(heap)
            self._released = (t, kind)
            out.append((rec, tag))
        return out

    def drain(self) -> list[tuple[Record, Any]]:
        """Return every record still held, in apply order (the end of the stream)."""
        out: list[tuple[Record, Any]] = []
        while self._heap:
            t, kind, _, rec, tag = heapq.heappop(self._heap)
            self._released = (t, kind)
            out.append((rec, tag))
        return out


def order_records(records: Iterable[Record], window_ns: int = REORDER_WINDOW_NS,
                  late: list[int] | None = None) -> Iterator[Record]:
    """Yield records in apply order: time, then sensor kind, then arrival.

    A record is held until every record that could still precede it has arrived: one whose
    time lies more than `window_ns` behind the newest time seen so far is released. A record
    that arrives later than that (its time already behind the released ones) is dropped and
    counted in ``late[0]``. The same rule (:class:`RecordOrder`) runs offline and live, so a
    live session and the build of its capture apply the same records in the same order.
    """
    order = RecordOrder(window_ns)
    for rec in records:
        order.push(rec)
        for r, _ in order.ready():
            yield r
    for r, _ in order.drain():
        yield r
    if late is not None:
        late[0] += order.late


def sorted_records(records: Sequence[Record], window_ns: int = REORDER_WINDOW_NS
                   ) -> tuple[list[Record], int]:
    """Return `records` in the order :func:`order_records` gives, and how many were late.

    The offline equivalent of :func:`order_records`. A record can only be late if its time lies
    more than `window_ns` behind the newest time before it; when no record is (the usual case)
    a stable sort gives the same order at a fraction of the cost of the heap.
    """
    n = len(records)
    if n == 0:
        return [], 0
    t = np.fromiter(map(attrgetter("t_ns"), records), dtype=np.int64, count=n)
    newest_before = np.maximum.accumulate(t)[:-1]
    if n > 1 and bool((t[1:] < newest_before - window_ns).any()):
        late = [0]
        out = list(order_records(records, window_ns, late))
        return out, late[0]
    kinds = np.fromiter(map(kind_order, records), dtype=np.int64, count=n)
    order = np.lexsort((np.arange(n), kinds, t))
    return [records[i] for i in order.tolist()], 0


# ---------------------------------------------------------------- statistics

@dataclass
class SensorCounts:
    """What happened to the readings of one sensor kind."""

    messages: int = 0
    readings: int = 0
    used: int = 0
    dropped_out_of_range: int = 0
    dropped_no_pose: int = 0
    dropped_no_geometry: int = 0
    clipped_by_window: int = 0
    cells_updated: int = 0


@dataclass
class LiftOff:
    """A foot leaving the ground: where the footholds stage decides the next step."""

    t_ns: int
    leg: str
    foot_world_m: F64  # (3,) sole position at lift-off
    body_pose: F64  # (4, 4) odom <- base_link


# ---------------------------------------------------------------- the pipeline

@dataclass
class _Chunk:
    """The records of one chunk, split by type, with their positions in the chunk."""

    js_seq: list[int] = field(default_factory=list)
    js_t: list[int] = field(default_factory=list)
    js_angles: list[F64] = field(default_factory=list)
    head_seq: list[int] = field(default_factory=list)
    head_pan: list[float] = field(default_factory=list)
    head_tilt: list[float] = field(default_factory=list)
    ff_seq: list[int] = field(default_factory=list)
    ff_leg: list[int] = field(default_factory=list)
    ff_force: list[F64] = field(default_factory=list)
    ff_t: list[int] = field(default_factory=list)
    imu_seq: list[int] = field(default_factory=list)
    imu_t: list[int] = field(default_factory=list)
    imu_gyro: list[F64] = field(default_factory=list)
    imu_accel: list[F64] = field(default_factory=list)
    pose_seq: list[int] = field(default_factory=list)
    pose_t: list[int] = field(default_factory=list)
    pose_mat: list[F64] = field(default_factory=list)
    head_range_seq: list[int] = field(default_factory=list)
    head_range_rec: list[Range] = field(default_factory=list)
    other_seq: list[int] = field(default_factory=list)
    other_rec: list[Record] = field(default_factory=list)


class Pipeline:
    """Records in, a base map, a global map, a trajectory and statistics out.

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
    """

    def __init__(self, cfg: Config, rules: RuleSet, *, pose_source: str = "legs",
                 on_liftoff: Callable[[Pipeline, LiftOff], None] | None = None,
                 gains: GainTable | None = None) -> None:
        if pose_source not in ("legs", "tf", "odometry"):
            raise ValueError(f"pose_source must be legs, tf or odometry, got {pose_source!r}")
        self.cfg = cfg
        self.rules = rules
        self.pose_source = pose_source
        self.on_liftoff = on_liftoff
        self.model = RobotModel.from_config(cfg.robot)
        s = cfg.sensors
        self.gains = gains if gains is not None else gain_table(
            rules, [s.laser.quality, s.ir.quality, s.foot.quality, s.scanner.quality])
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
        self._traj_t: list[NDArray[np.int64]] = []
        self._traj_p: list[F64] = []
        # carried state
        self._joint_index: dict[tuple[str, ...], tuple[NDArray[np.int64] | None, int, int]] = {}
        self._angles: F64 | None = None  # (6, 3) latest leg angles
        self._feet_b: F64 | None = None  # (6, 3) latest soles in base_link
        self._head: tuple[float, float] | None = None
        self._stance = np.zeros(len(LEG_NAMES), dtype=np.bool_)
        self._rp = np.full(2, np.nan)
        self._pose: F64 | None = None
        self._motion = 0.0
        self._hist_t = np.zeros(0, dtype=np.int64)
        self._hist_xy = np.zeros((0, 2))
        self._attitude = ImuAttitude(rest_tilt_max_rad=cfg.pose.rest_tilt_max_rad)
        self._imu_mount_set = False
        self._odometry = LegOdometry()
        self._rest = RestDetector()
        self._rest_rp = np.full(2, np.nan)  # the rest attitude at the latest joint sample
        self._legs = {leg: i for i, leg in enumerate(LEG_NAMES)}
        self._force_threshold_n = cfg.sensors.foot.contact_force_n
        self._last_cell = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)

    # ------------------------------------------------------------ public

    @property
    def trajectory(self) -> tuple[NDArray[np.int64], F64]:
        """Return the body trajectory: times (N,) int64 ns and positions (N, 3) in the world."""
        if not self._traj_t:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        return np.concatenate(self._traj_t), np.concatenate(self._traj_p)

    @property
    def pose(self) -> F64 | None:
        """Return the latest body pose odom <- base_link (4x4), or None before the first one."""
        return None if self._pose is None else self._pose.copy()

    def feed(self, records: Sequence[Record]) -> None:
        """Apply a chunk of records, already in apply order (:func:`order_records`)."""
        if not records:
            return
        # Transforms that change the tree (mounts) split the chunk, so each measurement sees
        # the tree as it stood at its place in the record order.
        start = 0
        for i in [i for i, rec in enumerate(records) if type(rec) is Transform]:
            rec = records[i]
            assert isinstance(rec, Transform)
            if not self._is_pose_transform(rec):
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

    def _is_pose_transform(self, rec: Transform) -> bool:
        p = self.cfg.pose
        return (not rec.static and self.pose_source == "tf"
                and rec.parent.lstrip("/") == p.world_frame
                and rec.child.lstrip("/") == p.body_frame)

    def _apply_transform(self, rec: Transform) -> None:
        self.tf.set(rec.parent, rec.child, rec.translation_m, rec.rotation_xyzw, rec.static)
        if self.pose_source == "legs" and not self._imu_mount_set:
            mount = self.tf.lookup(self.cfg.pose.body_frame, "imu_link")
            if mount is not None and rec.child.lstrip("/") == "imu_link":
                self._attitude.mount_rotation = mount[:3, :3].copy()
                self._imu_mount_set = True
        self._note_time(rec.t_ns)
        self.records_seen += 1

    def _note_time(self, t_ns: int) -> None:
        if self.first_t_ns is None or t_ns < self.first_t_ns:
            self.first_t_ns = t_ns
        if self.last_t_ns is None or t_ns > self.last_t_ns:
            self.last_t_ns = t_ns

    # ------------------------------------------------------------ one segment

    def _joint_layout(self, names: tuple[str, ...]) -> tuple[NDArray[np.int64] | None, int, int]:
        layout = self._joint_index.get(names)
        if layout is None:
            index = {n: i for i, n in enumerate(names)}
            legs = (np.array([index[n] for n in LEG_JOINT_NAMES], dtype=np.int64)
                    if all(n in index for n in LEG_JOINT_NAMES) else None)
            layout = (legs, index.get("head_pan", -1), index.get("head_tilt", -1))
            self._joint_index[names] = layout
        return layout

    def _in_contact(self, forces: list[F64]) -> NDArray[np.bool_]:
        """Return whether each force's magnitude exceeds the contact threshold."""
        thr2 = self._force_threshold_n ** 2
        try:
            f = np.array(forces, dtype=np.float64) if forces else np.zeros((0, 3))
        except ValueError:  # forces of different lengths
            f = np.zeros(0)
        if f.ndim != 2 or f.shape[1] < 3:  # not all (3,) arrays: one by one
            f = np.array([[float(x[0]), float(x[1]), float(x[2])] for x in forces],
                         dtype=np.float64).reshape(-1, 3)
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        return np.asarray(fx * fx + fy * fy + fz * fz > thr2, dtype=np.bool_)

    def _split(self, records: Sequence[Record]) -> _Chunk:
        # The one loop over every record: `type(rec) is` tests, most frequent types first, and
        # bound list appends, because a 10-minute walk has 370,000 records.
        c = _Chunk()
        world, body = self.cfg.pose.world_frame, self.cfg.pose.body_frame
        legs = self._legs
        ff_seq, ff_leg, ff_force, ff_t = c.ff_seq.append, c.ff_leg.append, \
            c.ff_force.append, c.ff_t.append
        js_seq, js_t, js_angles = c.js_seq.append, c.js_t.append, c.js_angles.append
        head_seq, head_pan, head_tilt = c.head_seq.append, c.head_pan.append, c.head_tilt.append
        layouts = self._joint_index
        for seq, rec in enumerate(records):
            kind = type(rec)
            if kind is FootForce:
                leg = legs.get(rec.leg)  # type: ignore[union-attr]
                if leg is None:
                    continue
                ff_seq(seq)
                ff_leg(leg)
                ff_force(rec.force_n)  # type: ignore[union-attr]
                ff_t(rec.t_ns)
            elif kind is JointState:
                layout = layouts.get(rec.names)  # type: ignore[union-attr]
                if layout is None:
                    layout = self._joint_layout(rec.names)  # type: ignore[union-attr]
                leg_idx, pan, tilt = layout
                pos = rec.position_rad  # type: ignore[union-attr]
                if leg_idx is not None:
                    js_seq(seq)
                    js_t(rec.t_ns)
                    js_angles(pos[leg_idx])
                if pan >= 0 and tilt >= 0:
                    head_seq(seq)
                    head_pan(float(pos[pan]))
                    head_tilt(float(pos[tilt]))
            elif kind is Range:
                assert isinstance(rec, Range)
                if rec.frame_id.lstrip("/") in HEAD_FRAMES or (
                        rec.sensor in ("laser", "ir")
                        and self.tf.lookup(body, rec.frame_id) is None):
                    c.head_range_seq.append(seq)
                    c.head_range_rec.append(rec)
                else:
                    c.other_seq.append(seq)
                    c.other_rec.append(rec)
            elif kind is Imu:
                assert isinstance(rec, Imu)
                c.imu_seq.append(seq)
                c.imu_t.append(rec.t_ns)
                c.imu_gyro.append(rec.angular_velocity_rps)
                c.imu_accel.append(rec.linear_acceleration_mps2)
            elif kind is Transform:  # a pose transform (the others split the chunk)
                assert isinstance(rec, Transform)
                c.pose_seq.append(seq)
                c.pose_t.append(rec.t_ns)
                c.pose_mat.append(pose_from_quat(rec.translation_m, rec.rotation_xyzw))
            elif kind is Odometry:
                assert isinstance(rec, Odometry)
                if (self.pose_source == "odometry" and rec.child.lstrip("/") == body
                        and rec.parent.lstrip("/") == world):
                    c.pose_seq.append(seq)
                    c.pose_t.append(rec.t_ns)
                    c.pose_mat.append(pose_from_quat(rec.position_m, rec.orientation_xyzw))
            elif kind is LaserScan or kind is PointCloud:
                c.other_seq.append(seq)
                c.other_rec.append(rec)
            elif kind is ScanRequest:
                assert isinstance(rec, ScanRequest)
                self.scan_requests.append(rec)
        return c

    def _feed_segment(self, records: Sequence[Record]) -> None:
        c = self._split(records)
        self.records_seen += len(records)
        self._note_time(records[0].t_ns)
        self._note_time(records[-1].t_ns)
        n_legs = len(LEG_NAMES)

        # -- stance of each leg just before every record position, and lift-off events
        ff_seq = np.asarray(c.ff_seq, dtype=np.int64)
        ff_leg = np.asarray(c.ff_leg, dtype=np.int64)
        ff_stance = self._in_contact(c.ff_force)

        def stance_before(seqs: NDArray[np.int64]) -> NDArray[np.bool_]:
            out = np.empty((len(seqs), n_legs), dtype=np.bool_)
            for leg in range(n_legs):
                sel = ff_leg == leg
                s_seq, s_val = ff_seq[sel], ff_stance[sel]
                j = np.searchsorted(s_seq, seqs, side="left") - 1
                col = np.where(j >= 0, s_val[np.maximum(j, 0)] if len(s_val) else False,
                               self._stance[leg])
                out[:, leg] = col
            return out

        # -- the pose at every pose sample
        js_seq = np.asarray(c.js_seq, dtype=np.int64)
        angles = (np.stack(c.js_angles).reshape(-1, n_legs, 3) if c.js_angles
                  else np.zeros((0, n_legs, 3)))
        feet_b = self.model.feet_fk(angles) if len(angles) else np.zeros((0, n_legs, 3))
        if self.pose_source == "legs":
            stance_js = stance_before(js_seq)
            # the feet's attitude where the robot stands still at the start (IMU calibration)
            rest_js = (self._rest.update(feet_b, stance_js) if self.cfg.pose.calibrate_at_rest
                       else np.full((len(js_seq), 2), np.nan))
            if c.imu_seq:
                imu_seq = np.asarray(c.imu_seq, dtype=np.int64)
                k = np.searchsorted(js_seq, imu_seq, side="left") - 1
                rest_imu = np.where((k >= 0)[:, None], rest_js[np.maximum(k, 0)]
                                    if len(rest_js) else self._rest_rp, self._rest_rp)
                rp_imu = self._attitude.update(np.asarray(c.imu_t, dtype=np.int64),
                                               np.stack(c.imu_gyro), np.stack(c.imu_accel),
                                               rest_imu)
                j = np.searchsorted(imu_seq, js_seq, side="left") - 1
                rp = np.where((j >= 0)[:, None], rp_imu[np.maximum(j, 0)], self._rp)
                self._rp = rp_imu[-1].copy()
            else:
                rp = np.repeat(self._rp[None], len(js_seq), 0)
            if len(rest_js):
                self._rest_rp = rest_js[-1].copy()
            poses = self._odometry.update(feet_b, stance_js, rp)
            pose_seq, pose_t = js_seq, np.asarray(c.js_t, dtype=np.int64)
        else:
            pose_seq = np.asarray(c.pose_seq, dtype=np.int64)
            pose_t = np.asarray(c.pose_t, dtype=np.int64)
            poses = np.stack(c.pose_mat) if c.pose_mat else np.zeros((0, 4, 4))

        # -- motion status at every pose sample (speed over the last half second)
        if len(pose_t):
            all_t = np.concatenate([self._hist_t, pose_t])
            all_xy = np.concatenate([self._hist_xy, poses[:, :2, 3]])
            motion = motion_status(speed_mps(all_t, all_xy)[len(self._hist_t):],
                                   self.cfg.robot.max_speed_mps)
            keep = all_t >= all_t[-1] - 1_000_000_000
            self._hist_t, self._hist_xy = all_t[keep], all_xy[keep]
            self._traj_t.append(pose_t.copy())
            self._traj_p.append(poses[:, :3, 3].copy())
        else:
            motion = np.zeros(0)

        def latest_pose(seqs: NDArray[np.int64]) -> tuple[NDArray[np.int64], F64, F64,
                                                          NDArray[np.bool_]]:
            """Index into this segment's poses (-1 = carried), poses, motion, and validity."""
            j = np.searchsorted(pose_seq, seqs, side="left") - 1
            have = (j >= 0) | (self._pose is not None)
            carried = self._pose if self._pose is not None else np.eye(4)
            p = np.where((j >= 0)[:, None, None], poses[np.maximum(j, 0)] if len(poses)
                         else carried, carried)
            m = np.where(j >= 0, motion[np.maximum(j, 0)] if len(motion) else 0.0,
                         self._motion)
            return j, p, m, have

        batches = _Batches()
        liftoffs: list[tuple[int, LiftOff]] = []
        # -- head range readings (LAURON's laser and IR on the pan-tilt head)
        if c.head_range_seq:
            self._head_ranges(c, batches, latest_pose)
        # -- foot contacts and lift-offs
        if c.ff_seq:
            self._foot_contacts(c, ff_seq, ff_leg, ff_stance, js_seq, feet_b, batches,
                                liftoffs, latest_pose)
        # -- scans, clouds and ranges of frames known to TF
        for seq, rec in zip(c.other_seq, c.other_rec, strict=True):
            self._frame_measurement(seq, rec, batches, latest_pose)

        # carry the state to the next segment
        if len(js_seq):
            self._angles = angles[-1].copy()
            self._feet_b = feet_b[-1].copy()
        if c.head_seq:
            self._head = (c.head_pan[-1], c.head_tilt[-1])
        if c.ff_seq:
            for leg in range(n_legs):
                sel = np.nonzero(ff_leg == leg)[0]
                if len(sel):
                    self._stance[leg] = ff_stance[sel[-1]]

        self._run(batches.table(), pose_seq, poses[:, :3, 3], liftoffs)
        if len(poses):
            self._pose = poses[-1].copy()
            self._motion = float(motion[-1])

    # ------------------------------------------------------------ measurements -> ops

    def _head_ranges(self, c: _Chunk, batches: _Batches,
                     latest_pose: Callable[..., Any]) -> None:
        seqs = np.asarray(c.head_range_seq, dtype=np.int64)
        recs = c.head_range_rec
        r = np.fromiter((x.range_m for x in recs), dtype=np.float64, count=len(recs))
        sensor = np.array([HEAD_FRAMES.get(x.frame_id.lstrip("/"), x.sensor) for x in recs])
        # head angles just before each reading
        h_seq = np.asarray(c.head_seq, dtype=np.int64)
        j = np.searchsorted(h_seq, seqs, side="left") - 1
        have_head = (j >= 0) | (self._head is not None)
        pan0, tilt0 = self._head if self._head is not None else (0.0, 0.0)
        jj = np.maximum(j, 0)
        pan = np.where(j >= 0, np.asarray(c.head_pan)[jj] if len(h_seq) else pan0, pan0)
        tilt = np.where(j >= 0, np.asarray(c.head_tilt)[jj] if len(h_seq) else tilt0, tilt0)
        _, poses, motion, have_pose = latest_pose(seqs)
        for name, kind in (("laser", SENSOR_LASER), ("ir", SENSOR_IR)):
            sel = sensor == name
            if not sel.any():
                continue
            counts = self.counts[name]
            scfg = getattr(self.cfg.sensors, name)
            n_sel = int(sel.sum())
            counts.messages += n_sel
            counts.readings += n_sel
            ok_range = valid_ranges(r, scfg.min_range_m, scfg.max_range_m)
            counts.dropped_out_of_range += int((sel & ~ok_range).sum())
            counts.dropped_no_geometry += int((sel & ok_range & ~have_head).sum())
            counts.dropped_no_pose += int((sel & ok_range & have_head & ~have_pose).sum())
            use = sel & ok_range & have_head & have_pose
            if not use.any():
                continue
            origins, ends = head_rays_world(pan[use], tilt[use], r[use], poses[use],
                                            self.model.head, name)
            t_use = np.fromiter((recs[i].t_ns for i in np.nonzero(use)[0]), dtype=np.int64)
            batches.add_rays(seqs[use], np.full(len(t_use), kind), t_use, motion[use], origins,
                             ends, np.ones(len(t_use), dtype=np.int64))

    def _foot_contacts(self, c: _Chunk, ff_seq: NDArray[np.int64], ff_leg: NDArray[np.int64],
                       ff_stance: NDArray[np.bool_], js_seq: NDArray[np.int64], feet_b: F64,
                       batches: _Batches, liftoffs: list[tuple[int, LiftOff]],
                       latest_pose: Callable[..., Any]) -> None:
        counts = self.counts["foot"]
        n = len(ff_seq)
        counts.messages += n
        # previous stance of the same leg, for lift-off detection
        prev = np.empty(n, dtype=np.bool_)
        for leg in range(len(LEG_NAMES)):
            sel = np.flatnonzero(ff_leg == leg)
            if len(sel):
                prev[sel[0]] = self._stance[leg]
                prev[sel[1:]] = ff_stance[sel[:-1]]
        j = np.searchsorted(js_seq, ff_seq, side="left") - 1
        have_js = (j >= 0) | (self._feet_b is not None)
        jj = np.maximum(j, 0)
        carried = self._feet_b if self._feet_b is not None else np.zeros((len(LEG_NAMES), 3))
        feet = np.where((j >= 0)[:, None, None], feet_b[jj] if len(feet_b) else carried,
                        carried)
        sole_b = feet[np.arange(n), ff_leg]
        _, poses, motion, have_pose = latest_pose(ff_seq)
        sole_w = np.einsum("nij,nj->ni", poses[:, :3, :3], sole_b) + poses[:, :3, 3]
        stance = ff_stance
        counts.readings += int(stance.sum())
        counts.dropped_no_geometry += int((stance & ~have_js).sum())
        counts.dropped_no_pose += int((stance & have_js & ~have_pose).sum())
        use = stance & have_js & have_pose
        foot_h = self.cfg.sensors.foot.foot_height_m
        ff_t = np.asarray(c.ff_t, dtype=np.int64)
        batches.add_feet(ff_seq[use], ff_t[use], sole_w[use], np.full(int(use.sum()), foot_h),
                         motion[use])
        lift = prev & ~ff_stance & have_js & have_pose
        for i in np.nonzero(lift)[0].tolist():
            liftoffs.append((int(ff_seq[i]), LiftOff(int(ff_t[i]), LEG_NAMES[ff_leg[i]],
                                                     sole_w[i].copy(), poses[i].copy())))

    def _frame_measurement(self, seq: int, rec: Record, batches: _Batches,
                           latest_pose: Callable[..., Any]) -> None:
        body = self.cfg.pose.body_frame
        if isinstance(rec, Range):
            name, kind = (rec.sensor, SENSOR_IR if rec.sensor == "ir" else SENSOR_LASER)
            scfg = getattr(self.cfg.sensors, "ir" if rec.sensor == "ir" else "laser")
            directions = np.array([[1.0, 0.0, 0.0]])
            ranges = np.array([rec.range_m])
            lo, hi = scfg.min_range_m, scfg.max_range_m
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
        mount = self.tf.lookup(body, rec.frame_id)
        if mount is None:
            counts.dropped_no_geometry += int(ok.sum())
            self.unmounted_frames.add(rec.frame_id.lstrip("/"))
            return
        _, poses, motion, have = latest_pose(np.array([seq], dtype=np.int64))
        if not have[0]:
            counts.dropped_no_pose += int(ok.sum())
            return
        origin, ends = frame_rays_world(mount, poses[0], directions[ok], ranges[ok])
        batches.add_rays(np.array([seq]), np.array([kind]), np.array([rec.t_ns]), motion[:1],
                         np.repeat(origin[None], len(ends), 0), ends, np.array([len(ends)]))

    # ------------------------------------------------------------ ops -> grid

    def _ensure_map(self, position_m: F64) -> BaseMap:
        if self.base_map is None:
            self.base_map = BaseMap(self.cfg.grid, center_m=position_m,
                                    global_map=self.global_map)
            self.cell_model = Integrator(self.gains)
        return self.base_map

    def _run(self, table: dict[str, Any], pose_seq: NDArray[np.int64], positions: F64,
             liftoffs: list[tuple[int, LiftOff]]) -> None:
        # The batches between two barriers -- a body position that moves the window, or a
        # lift-off, which reads the map -- go to the grid in one compiled call; every update
        # keeps its place in the record order. A position can only move the window when the
        # body has entered another cell, so only those positions are looked at one by one.
        res = np.asarray(self.cfg.grid.resolution_xy_m, dtype=np.float64)
        res3 = np.array([res, res, self.cfg.grid.resolution_z_m])
        cells = np.floor(positions / res3).astype(np.int64) if len(positions) else \
            np.zeros((0, 3), dtype=np.int64)
        prev = np.concatenate([self._last_cell[None], cells[:-1]]) if len(cells) else cells
        changed = np.nonzero((cells != prev).any(axis=1))[0]
        if len(cells):
            self._last_cell = cells[-1].copy()
        barriers = sorted([(int(pose_seq[k]), 0, int(k)) for k in changed.tolist()]
                          + [(seq, 1, i) for i, (seq, _) in enumerate(liftoffs)])
        b_seq = table["seq"]
        done = 0
        for seq, what, index in barriers:
            upto = int(np.searchsorted(b_seq, seq, side="left"))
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
        used = np.where(is_foot, 1, stop - start)
        for kind, name in SENSOR_NAMES.items():
            sel = kinds == kind
            if sel.any():
                counts = self.counts[name]
                counts.used += int(used[sel].sum())
                counts.clipped_by_window += int(stats[sel, 2].sum())
                counts.cells_updated += int(stats[sel, 0].sum() + stats[sel, 1].sum())


class _Batches:
    """The measurement batches of one segment, gathered as arrays and sorted by record order."""

    def __init__(self) -> None:
        self.parts: list[dict[str, Any]] = []
        self.origins: list[F64] = []
        self.ends: list[F64] = []
        self.n_rays = 0

    def add_rays(self, seq: NDArray[np.int64], kind: NDArray[np.int64], t_ns: NDArray[np.int64],
                 motion: F64, origins: F64, ends: F64, rays_per_batch: NDArray[np.int64]) -> None:
        """Add ray batches; batch i owns the next rays_per_batch[i] rows of origins/ends."""
        stop = self.n_rays + np.cumsum(rays_per_batch)
        start = stop - rays_per_batch
        self.n_rays = int(stop[-1]) if len(stop) else self.n_rays
        self.origins.append(origins)
        self.ends.append(ends)
        n = len(seq)
        self.parts.append({"seq": seq, "kind": kind, "t": t_ns, "motion": motion,
                           "is_foot": np.zeros(n, dtype=np.bool_), "start": start, "stop": stop,
                           "sole": np.zeros((n, 3)), "height": np.zeros(n)})

    def add_feet(self, seq: NDArray[np.int64], t_ns: NDArray[np.int64], soles: F64,
                 heights: F64, motion: F64) -> None:
        """Add foot-contact batches."""
        n = len(seq)
        zeros = np.zeros(n, dtype=np.int64)
        self.parts.append({"seq": seq, "kind": np.full(n, SENSOR_FOOT), "t": t_ns,
                           "motion": motion, "is_foot": np.ones(n, dtype=np.bool_),
                           "start": zeros, "stop": zeros, "sole": soles, "height": heights})

    def table(self) -> dict[str, Any]:
        """Return every batch as columns sorted by record position (one batch per record)."""
        keys = ("seq", "kind", "t", "motion", "is_foot", "start", "stop", "sole", "height")
        dtypes = (np.int64, np.int64, np.int64, np.float64, np.bool_, np.int64, np.int64,
                  np.float64, np.float64)
        if self.parts:
            cols = {k: np.concatenate([np.asarray(p[k], dtype=d) for p in self.parts])
                    for k, d in zip(keys, dtypes, strict=True)}
        else:
            cols = {k: np.zeros((0, 3) if k == "sole" else 0, dtype=d)
                    for k, d in zip(keys, dtypes, strict=True)}
        order = np.argsort(cols["seq"], kind="stable")
        out = {k: np.ascontiguousarray(v[order]) for k, v in cols.items()}
        out["origins"] = np.concatenate(self.origins) if self.origins else np.zeros((0, 3))
        out["ends"] = np.concatenate(self.ends) if self.ends else np.zeros((0, 3))
        return out


def choose_pose_source(requested: str, has_world_tf: bool, has_odometry: bool) -> str:
    """Return the pose source to use: the requested one, or for "auto" TF, odometry, then legs."""
    if requested != "auto":
        return requested
    if has_world_tf:
        return "tf"
    if has_odometry:
        return "odometry"
    return "legs"
