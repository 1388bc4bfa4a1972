"""The pose from TF or from odometry messages: any world frame, any body, any sensor frame.

With ``pose.source`` ``tf`` or ``odometry`` the pipeline looks every sensor up in one
:class:`aigtool.robot.tfbuffer.TfBuffer`: a reading in frame ``s`` at stamp ``t`` is placed by
``world <- s`` at ``t``, joined through whatever chain of static and moving edges the log's TF
holds (docs/frames.md). Odometry messages (nav_msgs/Odometry on any topic, its child the body)
become the moving edge ``parent <- body`` of that chain, in place of any TF edge into the body.

The body pose ``world <- body`` is still sampled, at every record of a moving edge on the
chain, for the trajectory, the motion status and the map window; a chain that never moves
(a fixed base, world = body) is sampled once, at the first record where it is known.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aigtool.config import PoseConfig
from aigtool.ingest.records import Odometry, Record, Transform
from aigtool.ingest.table import of_kinds
from aigtool.robot.tfbuffer import TfBuffer

__all__ = ["ChainPose", "PoseError", "PosePlan", "buffer_for", "new_buffer", "plan_pose"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def new_buffer(pose: PoseConfig) -> TfBuffer:
    """Return an empty TfBuffer with the limits and the prefix of ``config.pose``."""
    return TfBuffer(max_gap_ns=int(round(pose.max_tf_gap_s * 1e9)),
                    max_extrapolation_ns=int(round(pose.max_tf_extrapolation_s * 1e9)),
                    prefix=pose.tf_prefix)


def add_record(buf: TfBuffer, rec: Record, body: str, odometry: bool, seq: int) -> bool:
    """Add a Transform or (with `odometry`) an Odometry record to `buf`; return whether it went in.

    With `odometry` the body's parent edge comes from the odometry messages whose child is the
    body (an empty child, a PoseStamped's, is the body too); TF edges into the body are left out.
    """
    if type(rec) is Transform:
        if odometry and buf.norm(rec.child) == body:
            return False
        buf.add(rec.parent, rec.child, rec.translation_m, rec.rotation_xyzw, rec.static,
                rec.t_ns, seq)
        return True
    if odometry and type(rec) is Odometry:
        child = buf.norm(rec.child) or body
        if child != body:
            return False
        buf.add(rec.parent, child, rec.position_m, rec.orientation_xyzw, False, rec.t_ns, seq)
        return True
    return False


def buffer_for(records: Sequence[Record], pose: PoseConfig, odometry: bool) -> TfBuffer:
    """Return the TfBuffer of a whole log (records in apply order; positions from 0)."""
    buf = new_buffer(pose)
    body = buf.norm(pose.body_frame)
    for seq, rec in of_kinds(records, Transform, Odometry):
        add_record(buf, rec, body, odometry, seq)
    return buf


class ChainPose:
    """Lookups world <- frame for the pipeline, in a buffer known whole or filled as records come.

    Parameters
    ----------
    buffer : TfBuffer
        The transforms (and odometry poses).
    pose : PoseConfig
        The world and body frames.
    complete : bool
        The buffer holds the whole log (a build): lookups see every sample. Otherwise (a log fed
        record by record) a lookup sees only the samples of records before the reading.
    odometry : bool
        Odometry records are the body's moving edge.
    """

    def __init__(self, buffer: TfBuffer, pose: PoseConfig, *, complete: bool,
                 odometry: bool) -> None:
        self.buffer = buffer
        self.world = buffer.norm(pose.world_frame)
        self.body = buffer.norm(pose.body_frame)
        self.complete = complete
        self.odometry = odometry
        self.base = 0  # position of the current segment's first record in the apply order
        self._topology = -1
        self._pose_children: set[str] = set()
        self._moves = False

    def upto(self, seq: int) -> int | None:
        """Return the lookup limit of the record at segment position `seq` (None: all known)."""
        return None if self.complete else self.base + seq

    def feed(self, records: Sequence[Record]) -> None:
        """Add a segment's transforms to a buffer that is filled as records come."""
        if self.complete:
            return
        buf, body, odo = self.buffer, self.body, self.odometry
        for i, rec in enumerate(records):
            t = type(rec)
            if t is Transform or t is Odometry:
                add_record(buf, rec, body, odo, self.base + i)

    def _refresh(self) -> None:
        if self._topology == self.buffer.topology:
            return
        self._topology = self.buffer.topology
        chain = self.buffer.chain(self.world, self.body)
        self._pose_children = set()
        self._moves = False
        if chain is not None:
            for a, b in zip(chain, chain[1:], strict=False):
                child = a if self.buffer.parent_of(a) == b else b
                if not self.buffer.is_static(child):
                    self._pose_children.add(child)
            self._moves = bool(self._pose_children)

    @property
    def moves(self) -> bool:
        """Return whether the chain world -> body has a moving edge (as known so far)."""
        self._refresh()
        return self._moves

    def is_pose_record(self, rec: Record) -> bool:
        """Return whether `rec` is a sample of a moving edge of the chain world -> body."""
        self._refresh()
        if type(rec) is Transform:
            if rec.static or (self.odometry and self.buffer.norm(rec.child) == self.body):
                return False
            return self.buffer.norm(rec.child) in self._pose_children
        if type(rec) is Odometry and self.odometry:
            return (self.buffer.norm(rec.child) or self.body) in self._pose_children
        return False

    def body_poses(self, seq: I64, t_ns: I64) -> tuple[I64, I64, F64]:
        """Return the records (positions, stamps) that have a body pose, and the poses (N, 4, 4).

        The pose at a record is the one after it: its own sample counts.
        """
        keep, mats = [], []
        for i, (s, t) in enumerate(zip(seq.tolist(), t_ns.tolist(), strict=True)):
            m, _why = self.buffer.lookup(self.world, self.body, t, self.upto(s + 1))
            if m is not None:
                keep.append(i)
                mats.append(m)
        idx = np.asarray(keep, dtype=np.int64)
        poses = np.stack(mats) if mats else np.zeros((0, 4, 4))
        return seq[idx], t_ns[idx], poses

    def fixed_pose(self, records: Sequence[Record]) -> tuple[int, int, F64] | None:
        """Return (position, stamp, pose) of the first pose of a chain that never moves, or None.

        Position -1 when the chain is known before the segment's first record (the whole log
        in a build); else the first transform of the segment after which it is known.
        """
        t0 = records[0].t_ns
        m, _ = self.buffer.lookup(self.world, self.body, t0, self.upto(0))
        if m is not None:
            return -1, t0, m
        for s, rec in enumerate(records):
            if type(rec) is Transform or type(rec) is Odometry:
                m, _ = self.buffer.lookup(self.world, self.body, rec.t_ns, self.upto(s + 1))
                if m is not None:
                    return s, rec.t_ns, m
        return None

    def world_from(self, frame: str, t_ns: int, seq: int) -> tuple[F64 | None, str]:
        """Return (world <- frame at `t_ns`, "") or (None, why): a sensor's place in the world."""
        return self.buffer.lookup(self.world, frame, t_ns, self.upto(seq))

    def connected(self, frame: str) -> bool:
        """Return whether `frame` is in the world frame's tree."""
        return self.buffer.connected(self.world, frame)

    def why_not(self, frame: str) -> str:
        """Return one line on why `frame` has no place in the world (it is not connected)."""
        f = self.buffer.norm(frame)
        if f not in self.buffer.frames():
            return f"frame '{f}' is in no TF message"
        return (f"frame '{f}' (tree of '{self.buffer.ancestors(f)[-1]}') is not connected to "
                f"the world frame '{self.world}'")


class PoseError(ValueError):
    """The configured pose cannot come from this log; the message names the frame."""


@dataclass
class PosePlan:
    """Where a log's pose comes from: the source, its TF buffer, and one line saying why."""

    source: str
    buffer: TfBuffer | None
    why: str
    chain: list[str] | None = None


def _has_odometry(records: Sequence[Record], buf: TfBuffer, body: str) -> bool:
    return any((buf.norm(r.child) or body) == body for _, r in of_kinds(records, Odometry))


def plan_pose(pose: PoseConfig, records: Sequence[Record]) -> PosePlan:
    """Return the pose plan of a log (records in apply order) under ``config.pose``.

    ``auto`` takes TF when it joins the world and the body frames (or they are one frame: a
    fixed base), else odometry messages of the body, else leg odometry.

    Raises
    ------
    PoseError
        TF has a cycle, or the tf source is asked for and a frame of it is in no TF message or
        in another tree (the message names the frame).
    """
    src = pose.source
    if src == "legs":
        return PosePlan("legs", None, "pose.source = \"legs\": leg odometry with the IMU")
    odometry = src == "odometry"
    buf = buffer_for(records, pose, odometry)
    try:
        buf.check_cycles()
    except ValueError as exc:
        raise PoseError(str(exc)) from None
    world, body = buf.norm(pose.world_frame), buf.norm(pose.body_frame)
    chain = buf.chain(world, body)
    if src == "auto":
        if chain is not None and (world == body or world in buf.frames()):
            return PosePlan("tf", buf, f"auto: TF joins {world} and {body}", chain)
        if _has_odometry(records, buf, body):
            odo = buffer_for(records, pose, True)
            ch = odo.chain(world, body)
            if ch is not None:
                return PosePlan("odometry", odo, f"auto: odometry messages of {body}", ch)
        return PosePlan("legs", None, f"auto: no TF or odometry joins {world} and {body}: "
                                      "leg odometry")
    for key, f in (("world_frame", world), ("body_frame", body)):
        if world != body and f not in buf.frames():
            raise PoseError(f"pose.{key} '{f}' is in no TF message"
                            + (" (nor an odometry message)" if odometry else ""))
    if chain is None:
        raise PoseError(f"pose.body_frame '{body}' (tree of '{buf.ancestors(body)[-1]}') is not "
                        f"connected to pose.world_frame '{world}' (tree of "
                        f"'{buf.ancestors(world)[-1]}')")
    return PosePlan(src, buf, f"pose.source = \"{src}\"", chain)
