"""The column collectors of one segment: one per record kind (see :mod:`aigtool.chunk.columns`).

Each collector holds the fields of its kind's records with their positions in the segment
(``seq``), as lists (the loop) or arrays (the split a kind at a time), and turns them into the
arrays of :mod:`aigtool.robot.posestate`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES
from aigtool.ingest.records import Record, ScanRequest
from aigtool.robot import RobotModel
from aigtool.robot.contact import ContactDetector, force_norms
from aigtool.robot.posestate import ContactSamples, ImuSamples, LegSamples, PoseSamples

__all__ = ["HEAD_FRAMES", "FootColumns", "HeadColumns", "ImuColumns", "JointColumns",
           "PoseColumns", "RecordColumns", "SegmentColumns"]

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
        return np.asarray(self.norms() > threshold_n, dtype=np.bool_)

    def detect(self, detector: ContactDetector) -> ContactSamples:
        """Return the readings as arrays, the stance from `detector` (hysteresis, debouncing)."""
        leg = _i64(self.leg)
        return ContactSamples(_i64(self.seq), leg, detector.update(leg, self.norms()),
                              _i64(self.t))

    def norms(self) -> F64:
        """Return each force's magnitude |F| in newtons."""
        forces = self.force
        try:
            f = np.array(forces, dtype=np.float64) if len(forces) else np.zeros((0, 3))
        except ValueError:  # forces of different lengths
            f = np.zeros(0)
        if f.ndim != 2 or f.shape[1] < 3:  # not all (3,) arrays: one by one
            f = np.array([[float(x[0]), float(x[1]), float(x[2])] for x in forces],
                         dtype=np.float64).reshape(-1, 3)
        return force_norms(f)


@dataclass
class JointColumns:
    """JointState records with every leg joint: position, time, leg angles (18,)."""

    seq: list[int] = field(default_factory=list)
    t: list[int] = field(default_factory=list)
    angles: list[F64] = field(default_factory=list)

    def samples(self, model: RobotModel) -> LegSamples:
        """Return the samples with the soles in base_link (forward kinematics of `model`)."""
        n_legs = len(LEG_NAMES)
        angles = (np.stack(self.angles).reshape(-1, n_legs, 3) if len(self.angles)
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
        if not len(self.seq):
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
    """Records kept whole (one measurement each): position, record.

    `rec` is a list, or a :class:`~aigtool.ingest.table.RecordTable` (head ranges from
    Rows: the measurement reads its columns, ``aigtool/chunk/measure.py``).
    """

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
