"""The records of one segment split into columns: one collector per record kind.

:meth:`Splitter.split` is the one loop over every record of a segment (a 10-minute walk has
370,000 records): it appends each record's fields to the collector of its kind, with its position
in the segment (``seq``), so every later step works on arrays and finds "the latest sample before
this record" with a binary search. The collectors turn their lists into the arrays of
:mod:`aigtool.robot.posestate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES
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
)
from aigtool.robot import RobotModel
from aigtool.robot.framepose import ChainPose
from aigtool.robot.kinematics import LEG_JOINT_NAMES
from aigtool.robot.posestate import ContactSamples, ImuSamples, LegSamples, PoseSamples
from aigtool.robot.tf import TfTree
from aigtool.robot.transforms import pose_from_quat

__all__ = ["HEAD_FRAMES", "FootColumns", "HeadColumns", "ImuColumns", "JointColumns",
           "PoseColumns", "RecordColumns", "SegmentColumns", "Splitter"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

HEAD_FRAMES = {"laser_link": "laser", "ir_link": "ir"}
"""The frames of the range sensors on the pan-tilt head, and the sensor each one is."""


def _i64(values: list[int]) -> I64:
    return np.asarray(values, dtype=np.int64)


@dataclass
class FootColumns:
    """FootForce records: position, leg index (LEG_NAMES order), force vector, time."""

    seq: list[int] = field(default_factory=list)
    leg: list[int] = field(default_factory=list)
    force: list[F64] = field(default_factory=list)
    t: list[int] = field(default_factory=list)

    def samples(self, threshold_n: float) -> ContactSamples:
        """Return the readings as arrays; a foot is in stance while ``|F| > threshold_n``."""
        return ContactSamples(_i64(self.seq), _i64(self.leg), self.in_contact(threshold_n),
                              _i64(self.t))

    def in_contact(self, threshold_n: float) -> NDArray[np.bool_]:
        """Return whether each force's magnitude exceeds `threshold_n`."""
        forces = self.force
        thr2 = threshold_n ** 2
        try:
            f = np.array(forces, dtype=np.float64) if forces else np.zeros((0, 3))
        except ValueError:  # forces of different lengths
            f = np.zeros(0)
        if f.ndim != 2 or f.shape[1] < 3:  # not all (3,) arrays: one by one
            f = np.array([[float(x[0]), float(x[1]), float(x[2])] for x in forces],
                         dtype=np.float64).reshape(-1, 3)
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        return np.asarray(fx * fx + fy * fy + fz * fz > thr2, dtype=np.bool_)


@dataclass
class JointColumns:
    """JointState records with every leg joint: position, time, leg angles (18,)."""

    seq: list[int] = field(default_factory=list)
    t: list[int] = field(default_factory=list)
    angles: list[F64] = field(default_factory=list)

    def samples(self, model: RobotModel) -> LegSamples:
        """Return the samples with the soles in base_link (forward kinematics of `model`)."""
        n_legs = len(LEG_NAMES)
        angles = (np.stack(self.angles).reshape(-1, n_legs, 3) if self.angles
                  else np.zeros((0, n_legs, 3)))
        feet_b = model.feet_fk(angles) if len(angles) else np.zeros((0, n_legs, 3))
        return LegSamples(_i64(self.seq), _i64(self.t), feet_b)


@dataclass
class HeadColumns:
    """JointState records with both head joints: position, pan and tilt angles."""

    seq: list[int] = field(default_factory=list)
    pan: list[float] = field(default_factory=list)
    tilt: list[float] = field(default_factory=list)


@dataclass
class ImuColumns:
    """Imu records: position, time, angular velocity, linear acceleration."""

    seq: list[int] = field(default_factory=list)
    t: list[int] = field(default_factory=list)
    gyro: list[F64] = field(default_factory=list)
    accel: list[F64] = field(default_factory=list)

    def samples(self) -> ImuSamples | None:
        """Return the readings as arrays, or None if there are none."""
        if not self.seq:
            return None
        return ImuSamples(_i64(self.seq), _i64(self.t), np.stack(self.gyro),
                          np.stack(self.accel))


@dataclass
class PoseColumns:
    """Body poses from a pose Transform or Odometry record: position, time, 4x4 matrix."""

    seq: list[int] = field(default_factory=list)
    t: list[int] = field(default_factory=list)
    mat: list[F64] = field(default_factory=list)

    def samples(self) -> PoseSamples:
        """Return the poses as arrays."""
        poses = np.stack(self.mat) if self.mat else np.zeros((0, 4, 4))
        return PoseSamples(_i64(self.seq), _i64(self.t), poses)


@dataclass
class RecordColumns:
    """Records kept whole (one measurement each): position, record."""

    seq: list[int] = field(default_factory=list)
    rec: list[Record] = field(default_factory=list)


@dataclass
class SegmentColumns:
    """The records of one segment, one collector per kind (see :class:`Splitter`)."""

    feet: FootColumns = field(default_factory=FootColumns)
    joints: JointColumns = field(default_factory=JointColumns)
    head: HeadColumns = field(default_factory=HeadColumns)
    imu: ImuColumns = field(default_factory=ImuColumns)
    poses: PoseColumns = field(default_factory=PoseColumns)
    head_ranges: RecordColumns = field(default_factory=RecordColumns)  # Range on the head
    frame_readings: RecordColumns = field(default_factory=RecordColumns)  # in a TF frame
    scan_requests: list[ScanRequest] = field(default_factory=list)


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
        """Return the records' columns (a non-mount Transform is taken as a body pose)."""
        # `type(rec) is` tests, most frequent types first, and bound list appends: this loop
        # sees every record of the log.
        c = SegmentColumns()
        world, body = self.world_frame, self.body_frame
        odometry_poses = self.pose_source == "odometry"
        legs = self._legs
        feet, joints, head, poses = c.feet, c.joints, c.head, c.poses
        ff_seq, ff_leg, ff_force, ff_t = feet.seq.append, feet.leg.append, \
            feet.force.append, feet.t.append
        js_seq, js_t, js_angles = joints.seq.append, joints.t.append, joints.angles.append
        head_seq, head_pan, head_tilt = head.seq.append, head.pan.append, head.tilt.append
        imu_seq, imu_t, imu_gyro, imu_accel = c.imu.seq.append, c.imu.t.append, \
            c.imu.gyro.append, c.imu.accel.append
        pose_seq, pose_t, pose_mat = poses.seq.append, poses.t.append, poses.mat.append
        hr_seq, hr_rec = c.head_ranges.seq.append, c.head_ranges.rec.append
        fr_seq, fr_rec = c.frame_readings.seq.append, c.frame_readings.rec.append
        layouts = self._joint_index
        chain = self.chain
        if chain is not None:
            placeholder = np.eye(4)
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
                        and (not chain.connected(rec.frame_id) if chain is not None
                             else self.tf.lookup(body, rec.frame_id) is None)):
                    hr_seq(seq)
                    hr_rec(rec)
                else:
                    fr_seq(seq)
                    fr_rec(rec)
            elif kind is Imu:
                assert isinstance(rec, Imu)
                imu_seq(seq)
                imu_t(rec.t_ns)
                imu_gyro(rec.angular_velocity_rps)
                imu_accel(rec.linear_acceleration_mps2)
            elif kind is Transform or kind is Odometry:
                # with a chain: its moving edges' samples (evaluated later at their stamps);
                # else a pose transform (the others split the chunk), or the body's odometry
                mat = None
                if chain is not None:
                    mat = placeholder if chain.is_pose_record(rec) else None
                elif kind is Transform:
                    mat = pose_from_quat(rec.translation_m, rec.rotation_xyzw)  # type: ignore[union-attr]
                elif (odometry_poses and rec.child.lstrip("/") == body  # type: ignore[union-attr]
                        and rec.parent.lstrip("/") == world):  # type: ignore[union-attr]
                    mat = pose_from_quat(rec.position_m, rec.orientation_xyzw)  # type: ignore[union-attr]
                if mat is not None:
                    pose_seq(seq)
                    pose_t(rec.t_ns)
                    pose_mat(mat)
            elif kind is LaserScan or kind is PointCloud:
                fr_seq(seq)
                fr_rec(rec)
            elif kind is ScanRequest:
                assert isinstance(rec, ScanRequest)
                c.scan_requests.append(rec)
        return c
