"""The records of one segment split into columns: one collector per record kind.

:meth:`Splitter.split` sees every record of a segment (a 10-minute walk has 370,000 records):
it puts each record's fields into the collector of its kind, with its position in the segment
(``seq``), a record kind at a time on arrays (or in one loop for a few records), so every later
step works on arrays and finds "the latest sample before
this record" with a binary search. The collectors turn their columns (lists from the loop,
arrays from the split a kind at a time) into the arrays of :mod:`aigtool.robot.posestate`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from operator import attrgetter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.chunk.collectors import (
    HEAD_FRAMES,
    FootColumns,
    HeadColumns,
    ImuColumns,
    JointColumns,
    PoseColumns,
    RecordColumns,
    SegmentColumns,
)
from aigtool.config import LEG_NAMES
from aigtool.ingest.records import (
    KIND_RANKS,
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
)
from aigtool.ingest.table import FootRows, ImuRows, JointRows, RangeRows, RecordTable
from aigtool.robot.framepose import ChainPose
from aigtool.robot.kinematics import LEG_JOINT_NAMES
from aigtool.robot.tf import TfTree
from aigtool.robot.transforms import pose_from_quat

__all__ = ["HEAD_FRAMES", "FootColumns", "HeadColumns", "ImuColumns", "JointColumns",
           "PoseColumns", "RecordColumns", "SegmentColumns", "Splitter"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class Splitter:
    """Splits segments of records into :class:`SegmentColumns`.

    Parameters
    ----------
    pose_source : {"legs", "tf", "odometry"}
        Odometry records are body poses only with the odometry source.
    world_frame, body_frame : str
        The frames of a body pose (``config.pose``).
    tf : TfTree
        The mounts: a laser or IR range in a frame TF does not connect to the body is taken as
        a head range.
    chain : ChainPose, optional
        With the tf and odometry sources: which transforms and odometry records are body pose
        samples (a moving edge of the chain world -> body), and which frames TF connects. Its
        pose samples are placeholders; the pipeline evaluates the chain at their stamps.
    """

    def __init__(self, pose_source: str, world_frame: str, body_frame: str, tf: TfTree,
                 chain: ChainPose | None = None) -> None:
        self.pose_source = pose_source
        self.world_frame = world_frame
        self.body_frame = body_frame
        self.tf = tf
        self.chain = chain
        self._legs = {leg: i for i, leg in enumerate(LEG_NAMES)}
        self._leg_code: defaultdict[str, int] = defaultdict(lambda: -1, self._legs)
        self._joint_index: dict[tuple[str, ...], tuple[I64 | None, int, int]] = {}

    def _joint_layout(self, names: tuple[str, ...]) -> tuple[I64 | None, int, int]:
        """Return where a JointState's names hold the leg joints, head_pan and head_tilt."""
        layout = self._joint_index.get(names)
        if layout is None:
            index = {n: i for i, n in enumerate(names)}
            legs = (np.array([index[n] for n in LEG_JOINT_NAMES], dtype=np.int64)
                    if all(n in index for n in LEG_JOINT_NAMES) else None)
            layout = (legs, index.get("head_pan", -1), index.get("head_tilt", -1))
            self._joint_index[names] = layout
        return layout

    def split(self, records: Sequence[Record]) -> SegmentColumns:
        """Return the records' columns (a non-mount Transform is taken as a body pose).

        A segment of :data:`COLUMN_MIN` records or more is split a record kind at a time on
        arrays (:meth:`_split_columns`), a smaller one (a live session's few records) in one
        loop (:meth:`_split_loop`); both give the same columns (tested).
        """
        if len(records) >= COLUMN_MIN:
            if isinstance(records, RecordTable):
                return self._split_table(records)
            return self._split_columns(records)
        return self._split_loop(records)

    def _split_loop(self, records: Sequence[Record]) -> SegmentColumns:
        """Return the columns of :meth:`split`, one record at a time."""
        # `type(rec) is` tests, most frequent types first, and bound list appends.
        c = SegmentColumns()
        legs = self._legs
        feet, joints, head = c.feet, c.joints, c.head
        ff_seq, ff_leg, ff_force, ff_t = feet.seq.append, feet.leg.append, \
            feet.force.append, feet.t.append
        js_seq, js_t, js_angles = joints.seq.append, joints.t.append, joints.angles.append
        head_seq, head_pan, head_tilt = head.seq.append, head.pan.append, head.tilt.append
        imu_seq, imu_t, imu_gyro, imu_accel = c.imu.seq.append, c.imu.t.append, \
            c.imu.gyro.append, c.imu.accel.append
        layouts = self._joint_index
        other = self._other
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
            elif kind is Imu:
                assert isinstance(rec, Imu)
                imu_seq(seq)
                imu_t(rec.t_ns)
                imu_gyro(rec.angular_velocity_rps)
                imu_accel(rec.linear_acceleration_mps2)
            else:
                other(c, seq, rec)
        return c

    def _split_columns(self, records: Sequence[Record]) -> SegmentColumns:
        """Return the columns of :meth:`split`, a record kind at a time.

        The kind of every record is found in one pass; foot forces, joint states and IMU
        readings (most of a log) then go to their columns by index arrays, the others through
        :meth:`_other` in record order.
        """
        c = SegmentColumns()
        n = len(records)
        code = np.fromiter(map(_KIND_CODE.__getitem__, map(type, records)), dtype=np.int8,
                           count=n)
        get = records.__getitem__
        idx = np.flatnonzero(code == _FOOT)
        if len(idx):
            self._split_feet(c, idx, list(map(get, idx.tolist())))
        idx = np.flatnonzero(code == _JOINTS)
        if len(idx):
            self._split_joints(c, idx, list(map(get, idx.tolist())))
        idx = np.flatnonzero(code == _IMU)
        if len(idx):
            self._split_imu(c, idx, list(map(get, idx.tolist())))
        idx = np.flatnonzero(code == _RANGE)
        frame_ranges: list[int] = []
        if len(idx):
            frame_ranges = self._split_ranges(c, idx, list(map(get, idx.tolist())))
        rest = np.flatnonzero(code >= _OTHER).tolist()
        if frame_ranges:
            rest = sorted(rest + frame_ranges)
        other = self._other
        for seq in rest:
            other(c, seq, records[seq])
        return c

    def _split_feet(self, c: SegmentColumns, idx: I64, sub: list[Any]) -> None:
        """Put the foot forces `sub` (at positions `idx`) into `c`."""
        leg = np.fromiter(map(self._leg_code.__getitem__, map(_leg, sub)), dtype=np.int64,
                          count=len(sub))
        t = np.fromiter(map(_t_ns, sub), dtype=np.int64, count=len(sub))
        force = list(map(_force, sub))
        keep = leg >= 0
        if not keep.all():
            force = [f for f, k in zip(force, keep.tolist(), strict=True) if k]
            idx, leg, t = idx[keep], leg[keep], t[keep]
        c.feet = FootColumns(idx, leg, force, t)  # type: ignore[arg-type]

    def _split_imu(self, c: SegmentColumns, idx: I64, sub: list[Any]) -> None:
        """Put the IMU readings `sub` (at positions `idx`) into `c`."""
        c.imu = ImuColumns(idx, np.fromiter(map(_t_ns, sub), dtype=np.int64,  # type: ignore[arg-type]
                                            count=len(sub)),
                           list(map(_gyro, sub)), list(map(_accel, sub)))

    def _split_ranges(self, c: SegmentColumns, idx: I64, sub: list[Any]) -> list[int]:
        """Put the head ranges of `sub` (at positions `idx`) into `c`; return the others' places."""
        where: dict[tuple[str, str], bool] = {}
        on_head = np.fromiter(
            (where[key] if key in where else where.setdefault(key, self._on_head(*key))
             for key in zip(map(_frame_id, sub), map(_sensor, sub), strict=True)),
            dtype=np.bool_, count=len(sub))
        c.head_ranges = RecordColumns(idx[on_head].tolist(),
                                      [r for r, h in zip(sub, on_head.tolist(), strict=True)
                                       if h])
        return idx[~on_head].tolist()  # type: ignore[no-any-return]

    def _on_head(self, frame_id: str, sensor: str) -> bool:
        """Return whether a Range in `frame_id` of `sensor` is a head range (see :meth:`_other`)."""
        chain = self.chain
        return frame_id.lstrip("/") in HEAD_FRAMES or (
            sensor in ("laser", "ir")
            and (not chain.connected(frame_id) if chain is not None
                 else self.tf.lookup(self.body_frame, frame_id) is None))

    def _split_joints(self, c: SegmentColumns, idx: I64, sub: list[JointState]) -> None:
        """Put the joint states `sub` (at positions `idx`) into the leg and head columns."""
        # A decoder gives the records of a batch one names tuple: group by the tuple's
        # identity (equal tuples in several groups have one layout, and are merged below).
        names = list(map(_names, sub))
        ids = np.fromiter(map(id, names), dtype=np.uint64, count=len(names))
        order = np.argsort(ids, kind="stable")
        legs: list[tuple[I64, Any, Any]] = []
        heads: list[tuple[I64, Any, Any]] = []
        for members in np.split(order, np.flatnonzero(np.diff(ids[order])) + 1):
            leg_idx, pan, tilt = self._joint_layout(names[int(members[0])])
            if leg_idx is None and not (pan >= 0 and tilt >= 0):
                continue
            members = np.sort(members)
            rows = [sub[i] for i in members.tolist()]
            try:
                pos = np.array(list(map(_position, rows)))
            except ValueError:  # positions of different lengths: one by one, as the loop does
                pos = None
            if pos is not None and pos.ndim != 2:
                pos = None
            at = idx[members]
            if leg_idx is not None:
                legs.append((at, np.fromiter(map(_t_ns, rows), dtype=np.int64, count=len(rows)),
                             pos[:, leg_idx] if pos is not None
                             else np.array([r.position_rad[leg_idx] for r in rows])))
            if pan >= 0 and tilt >= 0:
                heads.append((at, pos[:, pan] if pos is not None
                              else np.array([float(r.position_rad[pan]) for r in rows]),
                              pos[:, tilt] if pos is not None
                              else np.array([float(r.position_rad[tilt]) for r in rows])))
        _set_joints(c, legs, heads)

    def _split_table(self, tab: RecordTable) -> SegmentColumns:
        """Return the columns of :meth:`split` from a table: its Rows without making records.

        A kind whose records all come from :class:`~aigtool.ingest.table.Rows` (the batch
        decoder's columns) is taken from their arrays; a kind with records of a plain list
        among them, and the other kinds, go as :meth:`_split_columns` takes them.
        """
        c = SegmentColumns()
        code = _RANK_CODE[tab.ranks()]
        get = tab.__getitem__

        def of_kind(kind: int, rows_type: type) -> tuple[I64, list[Any], bool]:
            # the positions of one kind, their groups, and whether all are `rows_type` parts
            idx = np.flatnonzero(code == kind)
            groups = tab.groups(idx)
            return idx, groups, all(isinstance(g[0], rows_type) for g in groups)

        def records(idx: I64) -> list[Record]:
            return list(map(get, idx.tolist()))

        idx, groups, whole = of_kind(_FOOT, FootRows)
        if whole:
            self._table_feet(c, groups)
        else:
            self._split_feet(c, idx, records(idx))
        idx, groups, whole = of_kind(_JOINTS, JointRows)
        if whole:
            self._table_joints(c, groups)
        else:
            self._split_joints(c, idx, records(idx))
        idx, groups, whole = of_kind(_IMU, ImuRows)
        if whole:
            if groups:
                seq, t, gyro, accel = _merged_many(
                    [(at, g.t[rows], g.gyro[rows], g.accel[rows])  # type: ignore[attr-defined]
                     for g, at, rows in groups])
                c.imu = ImuColumns(seq, t, gyro, accel)  # type: ignore[arg-type]
        elif len(idx):
            self._split_imu(c, idx, records(idx))
        frame_ranges: list[int] = []
        idx, groups, whole = of_kind(_RANGE, RangeRows)
        if whole:
            head_at = [at for g, at, _ in groups
                       if self._on_head(g.frame_id, g.sensor)]  # type: ignore[attr-defined]
            if head_at:
                at = np.sort(np.concatenate(head_at))
                c.head_ranges = RecordColumns(at.tolist(), tab.take(at))  # type: ignore[arg-type]
            frame_ranges = [int(i) for g, at, _ in groups
                            if not self._on_head(g.frame_id, g.sensor)  # type: ignore[attr-defined]
                            for i in at.tolist()]
        elif len(idx):
            frame_ranges = self._split_ranges(c, idx, records(idx))
        rest = np.flatnonzero(code >= _OTHER).tolist()
        if frame_ranges:
            rest = sorted(rest + frame_ranges)
        other = self._other
        for seq in rest:
            other(c, seq, get(seq))
        return c

    def _table_feet(self, c: SegmentColumns, groups: list[tuple[Any, I64, I64]]) -> None:
        """Put the foot forces of FootRows groups (part, positions, rows) into `c`."""
        parts = []
        for g, at, rows in groups:
            leg = self._leg_code[g.leg]
            if leg >= 0:
                parts.append((at, np.full(len(at), leg, dtype=np.int64), g.force[rows],
                              g.t[rows]))
        if parts:
            seq, leg_v, force, t = _merged_many(parts)
            c.feet = FootColumns(seq, leg_v, force, t)  # type: ignore[arg-type]

    def _table_joints(self, c: SegmentColumns, groups: list[tuple[Any, I64, I64]]) -> None:
        """Put the joint states of JointRows groups (part, positions, rows) into `c`."""
        legs: list[tuple[I64, Any, Any]] = []
        heads: list[tuple[I64, Any, Any]] = []
        for g, at, rows in groups:
            leg_idx, pan, tilt = self._joint_layout(g.names)
            if leg_idx is None and not (pan >= 0 and tilt >= 0):
                continue
            pos = g.position[rows]
            if leg_idx is not None:
                legs.append((at, g.t[rows], pos[:, leg_idx]))
            if pan >= 0 and tilt >= 0:
                heads.append((at, pos[:, pan], pos[:, tilt]))
        _set_joints(c, legs, heads)

    def _other(self, c: SegmentColumns, seq: int, rec: Record) -> None:
        """Put one record that is no foot force, joint state or IMU reading into `c`."""
        kind = type(rec)
        chain = self.chain
        if kind is Range:
            assert isinstance(rec, Range)
            if self._on_head(rec.frame_id, rec.sensor):
                c.head_ranges.seq.append(seq)
                c.head_ranges.rec.append(rec)
            else:
                c.frame_readings.seq.append(seq)
                c.frame_readings.rec.append(rec)
        elif kind is Transform or kind is Odometry:
            # with a chain: its moving edges' samples (evaluated later at their stamps);
            # else a pose transform (the others split the chunk), or the body's odometry
            mat = None
            if chain is not None:
                mat = _PLACEHOLDER if chain.is_pose_record(rec) else None
            elif kind is Transform:
                mat = pose_from_quat(rec.translation_m, rec.rotation_xyzw)  # type: ignore[union-attr]
            elif (self.pose_source == "odometry"
                  and rec.child.lstrip("/") == self.body_frame  # type: ignore[union-attr]
                  and rec.parent.lstrip("/") == self.world_frame):  # type: ignore[union-attr]
                mat = pose_from_quat(rec.position_m, rec.orientation_xyzw)  # type: ignore[union-attr]
            if mat is not None:
                c.poses.seq.append(seq)
                c.poses.t.append(rec.t_ns)
                c.poses.mat.append(mat)
        elif kind is LaserScan or kind is PointCloud:
            c.frame_readings.seq.append(seq)
            c.frame_readings.rec.append(rec)
        elif kind is ScanRequest:
            assert isinstance(rec, ScanRequest)
            c.scan_requests.append(rec)


COLUMN_MIN = 64
"""Records in a segment from which :meth:`Splitter.split` works on arrays, not record by record."""

_FOOT, _JOINTS, _IMU, _RANGE, _OTHER, _UNKNOWN = 0, 1, 2, 3, 4, 5
_KIND_CODE: defaultdict[type, int] = defaultdict(lambda: _UNKNOWN, {
    FootForce: _FOOT, JointState: _JOINTS, Imu: _IMU, Range: _RANGE, Transform: _OTHER,
    Odometry: _OTHER, LaserScan: _OTHER, PointCloud: _OTHER, ScanRequest: _OTHER})
# the Splitter's code of each kind rank (aigtool.ingest.records.kind_order)
_RANK_CODE = np.array([_KIND_CODE[k] for k in sorted(KIND_RANKS, key=KIND_RANKS.__getitem__)],
                      dtype=np.int8)
_PLACEHOLDER = np.eye(4)  # a chain's pose sample, evaluated later (never written to)
_leg = attrgetter("leg")
_t_ns = attrgetter("t_ns")
_force = attrgetter("force_n")
_gyro = attrgetter("angular_velocity_rps")
_accel = attrgetter("linear_acceleration_mps2")
_names = attrgetter("names")
_frame_id = attrgetter("frame_id")
_sensor = attrgetter("sensor")
_position = attrgetter("position_rad")


def _set_joints(c: SegmentColumns, legs: list[tuple[I64, Any, Any]],
                heads: list[tuple[I64, Any, Any]]) -> None:
    """Set the leg and head joint columns of `c` from groups (positions, two columns)."""
    if legs:
        seq, t, angles = _merged(legs)
        c.joints = JointColumns(seq, t, angles)  # type: ignore[arg-type]
    if heads:
        seq, pan_v, tilt_v = _merged(heads)
        c.head = HeadColumns(seq, pan_v, tilt_v)  # type: ignore[arg-type]


def _merged_many(parts: list[tuple[Any, ...]]) -> tuple[Any, ...]:
    """Return the columns of several groups (positions first, then columns), in record order."""
    if len(parts) == 1:
        return parts[0]
    seq = np.concatenate([p[0] for p in parts])
    order = np.argsort(seq, kind="stable")
    return (seq[order], *(np.concatenate([p[k] for p in parts])[order]
                          for k in range(1, len(parts[0]))))


def _merged(parts: list[tuple[I64, Any, Any]]) -> tuple[I64, Any, Any]:
    """Return the columns of several groups of records as one, in record order."""
    if len(parts) == 1:
        return parts[0]
    seq = np.concatenate([p[0] for p in parts])
    order = np.argsort(seq, kind="stable")
    return (seq[order], np.concatenate([p[1] for p in parts])[order],
            np.concatenate([p[2] for p in parts])[order])
