"""The body pose carried through a log: its source, the legs' state, the IMU's attitude, the path.

:class:`PoseState` is everything the pipeline keeps about where the body is, from one segment of
records to the next: which source gives the pose (leg odometry, a TF transform or an odometry
message, docs/pipeline.md "Pose"), the stance and sole positions of the legs, the IMU attitude
and its rest calibration, the latest pose and motion status, the speed history and the
trajectory. Its inputs are the samples of one segment as arrays (:class:`LegSamples`,
:class:`ContactSamples`, :class:`ImuSamples`, :class:`PoseSamples`), each with its position in
the segment's record order; :meth:`PoseState.advance` gives the segment's poses
(:class:`SegmentPoses`), which every measurement of the segment looks up. Because every piece of
state carries over, a log fed in one segment or record by record gives the same poses.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES, PoseConfig
from aigtool.robot.attitude import ImuAttitude, stance_plane_rp
from aigtool.robot.observe import motion_status, motion_status_of_few, speed_mps
from aigtool.robot.pose import LegOdometry, RestDetector
from aigtool.robot.tf import TfTree

__all__ = ["POSE_SOURCES", "ContactSamples", "ImuSamples", "LegSamples", "PoseSamples",
           "PoseState", "SegmentPoses"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

POSE_SOURCES = ("legs", "tf", "odometry")
FEW = 32
"""Up to this many samples a lookup walks them in Python (a live feed of a few frames), with
the same results as its numpy form for many."""
SPEED_HISTORY_NS = 1_000_000_000
"""The body positions kept for the speed estimate (the speed looks back half of this)."""


def _before(seq: I64, seqs: I64) -> list[int] | None:
    """Return ``np.searchsorted(seq, seqs, side="left") - 1`` as a list, for a few of each.

    None when either is longer than :data:`FEW` (the caller takes numpy).
    """
    if len(seq) > FEW or len(seqs) > FEW:
        return None
    s = seq.tolist()
    return [bisect_left(s, x) - 1 for x in seqs.tolist()]


def _no_pair(rp: F64) -> bool:
    """Return whether the roll and pitch `rp` (2,) lack a number (either is NaN)."""
    roll, pitch = rp.tolist()
    return math.isnan(roll) or math.isnan(pitch)


def _take_before(rows: F64, carried: F64, js: list[int] | None) -> F64 | None:
    """Return ``np.where((j >= 0)[:, None], rows[max(j, 0)], carried)`` for the list `js`.

    The row before each record (`js` from :func:`_before`), or the carried one where there is
    none; None when `js` is None or mixes both (the caller takes numpy).
    """
    if js is None:
        return None
    if len(rows) and all(j >= 0 for j in js):
        return rows[js]
    if not any(j >= 0 for j in js):
        return np.repeat(carried[None], len(js), 0)
    return None


@dataclass
class LegSamples:
    """The joint samples of one segment: record positions, times, soles (N, 6, 3) in base_link."""

    seq: I64
    t_ns: I64
    feet_b: F64


@dataclass
class ContactSamples:
    """The foot force readings of one segment: record positions, leg indices, stance, times."""

    seq: I64
    leg: I64
    stance: NDArray[np.bool_]
    t_ns: I64


@dataclass
class ImuSamples:
    """The IMU readings of one segment: record positions, times, gyro and accelerometer (N, 3)."""

    seq: I64
    t_ns: I64
    gyro_rps: F64
    accel_mps2: F64


@dataclass
class PoseSamples:
    """Body poses odom <- base_link (N, 4, 4) at record positions `seq` and times `t_ns`."""

    seq: I64
    t_ns: I64
    poses: F64


@dataclass
class SegmentPoses:
    """The poses of one segment with their motion status, and the pose carried into it."""

    seq: I64
    t_ns: I64
    poses: F64
    motion: F64
    carried_pose: F64 | None
    carried_motion: float

    def latest(self, seqs: I64) -> tuple[F64, F64, NDArray[np.bool_]]:
        """Return the pose, the motion status and whether there is a pose before each record.

        The pose of a record is the latest one before it in the record order: one of this
        segment, or the one carried into it (the identity, flagged as missing, before the first).
        """
        js = _before(self.seq, seqs)
        if js is not None and len(self.poses) and all(j >= 0 for j in js):
            # a few records, each after one of this segment's poses: one lookup each
            return self.poses[js], self.motion[js], np.ones(len(js), dtype=np.bool_)
        j = np.searchsorted(self.seq, seqs, side="left") - 1
        have = (j >= 0) | (self.carried_pose is not None)
        carried = self.carried_pose if self.carried_pose is not None else np.eye(4)
        p = np.where((j >= 0)[:, None, None], self.poses[np.maximum(j, 0)] if len(self.poses)
                     else carried, carried)
        m = np.where(j >= 0, self.motion[np.maximum(j, 0)] if len(self.motion) else 0.0,
                     self.carried_motion)
        return p, m, have


class PoseState:
    """The body pose and the legs' state, carried from one segment of records to the next.

    Parameters
    ----------
    source : {"legs", "tf", "odometry"}
        Where the body pose comes from.
    pose : PoseConfig
        ``config.pose``: the world and body frames, the rest calibration.
    max_speed_mps : float
        The speed at which the motion status is 1.
    """

    def __init__(self, source: str, pose: PoseConfig, max_speed_mps: float) -> None:
        if source not in POSE_SOURCES:
            raise ValueError(f"pose_source must be legs, tf or odometry, got {source!r}")
        self.source = source
        self.world_frame = pose.world_frame
        self.body_frame = pose.body_frame
        self.calibrate_at_rest = pose.calibrate_at_rest
        self.max_speed_mps = max_speed_mps
        n_legs = len(LEG_NAMES)
        self.stance = np.zeros(n_legs, dtype=np.bool_)  # latest stance of each leg
        self.feet_b: F64 | None = None  # (6, 3) latest soles in base_link
        self._pose: F64 | None = None
        self._motion = 0.0
        self._rp = np.full(2, np.nan)
        self._rest_rp = np.full(2, np.nan)  # the rest attitude at the latest joint sample
        self._plane_rp = np.full(2, np.nan)  # the stance feet's attitude there
        self._relevel = np.full(2, np.nan)  # a relevel after the latest joint sample
        self._attitude = ImuAttitude(rest_tilt_max_rad=pose.rest_tilt_max_rad)
        self._imu_mount_set = False
        self._odometry = LegOdometry()
        self._rest = RestDetector()
        # the speed history as lists (times in ns, (x, y) in metres): a live feed adds one
        # sample to it at a time
        self._hist_t: list[int] = []
        self._hist_xy: list[list[float]] = []
        self._hist_sorted = True  # the history's times never decrease (the lists' path)
        self._traj_t: list[I64] = []
        self._traj_p: list[F64] = []

    # ------------------------------------------------------------ public

    @property
    def pose(self) -> F64 | None:
        """Return the latest body pose odom <- base_link (4x4), or None before the first one."""
        return None if self._pose is None else self._pose.copy()

    @property
    def trajectory(self) -> tuple[I64, F64]:
        """Return the body trajectory: times (N,) int64 ns and positions (N, 3) in the world."""
        if not self._traj_t:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        return np.concatenate(self._traj_t), np.concatenate(self._traj_p)

    def is_pose_transform(self, parent: str, child: str, static: bool) -> bool:
        """Return whether a transform is a body pose sample (with the TF source)."""
        return (not static and self.source == "tf" and parent.lstrip("/") == self.world_frame
                and child.lstrip("/") == self.body_frame)

    def mount_changed(self, tf: TfTree, child: str) -> None:
        """Take the IMU's mount rotation from `tf` once a transform to ``imu_link`` gives it."""
        if self.source == "legs" and not self._imu_mount_set:
            mount = tf.lookup(self.body_frame, "imu_link")
            if mount is not None and child.lstrip("/") == "imu_link":
                self._attitude.mount_rotation = mount[:3, :3].copy()
                self._imu_mount_set = True

    # ------------------------------------------------------------ one segment

    def stance_before(self, contacts: ContactSamples, seqs: I64) -> NDArray[np.bool_]:
        """Return the stance (len(seqs), 6) of each leg just before each record position."""
        n_legs = len(LEG_NAMES)
        if len(seqs) <= FEW and len(contacts.seq) <= FEW:
            # a feed of a few frames: one walk through the readings instead of numpy per leg
            readings = list(zip(contacts.seq.tolist(), contacts.leg.tolist(),
                                contacts.stance.tolist(), strict=True))
            if all(0 <= leg < n_legs for _, leg, _ in readings):
                rows = []
                for s in seqs.tolist():
                    cur = self.stance.tolist()
                    for r_seq, leg, st in readings:
                        if r_seq >= s:
                            break
                        cur[leg] = st
                    rows.append(cur)
                return np.array(rows, dtype=np.bool_).reshape(len(seqs), n_legs)
        out = np.empty((len(seqs), n_legs), dtype=np.bool_)
        for leg in range(n_legs):
            sel = contacts.leg == leg
            s_seq, s_val = contacts.seq[sel], contacts.stance[sel]
            j = np.searchsorted(s_seq, seqs, side="left") - 1
            col = np.where(j >= 0, s_val[np.maximum(j, 0)] if len(s_val) else False,
                           self.stance[leg])
            out[:, leg] = col
        return out

    def previous_stance(self, contacts: ContactSamples) -> NDArray[np.bool_]:
        """Return the stance of the same leg before each force reading (lift-off detection)."""
        n_legs = len(LEG_NAMES)
        if len(contacts.seq) <= FEW:
            legs = contacts.leg.tolist()
            if all(0 <= leg < n_legs for leg in legs):
                cur = self.stance.tolist()
                out = []
                for leg, st in zip(legs, contacts.stance.tolist(), strict=True):
                    out.append(cur[leg])
                    cur[leg] = st
                return np.array(out, dtype=np.bool_)
        prev = np.empty(len(contacts.seq), dtype=np.bool_)
        for leg in range(n_legs):
            sel = np.flatnonzero(contacts.leg == leg)
            if len(sel):
                prev[sel[0]] = self.stance[leg]
                prev[sel[1:]] = contacts.stance[sel[:-1]]
        return prev

    def feet_before(self, legs: LegSamples, seqs: I64) -> tuple[F64, NDArray[np.bool_]]:
        """Return the soles (len(seqs), 6, 3) in base_link before each record, and whether known."""
        js = _before(legs.seq, seqs)
        if js is not None and len(legs.feet_b) and all(j >= 0 for j in js):
            # a few records, each after one of this segment's joint samples: one lookup
            return legs.feet_b[js], np.ones(len(js), dtype=np.bool_)
        j = np.searchsorted(legs.seq, seqs, side="left") - 1
        have = (j >= 0) | (self.feet_b is not None)
        jj = np.maximum(j, 0)
        carried = self.feet_b if self.feet_b is not None else np.zeros((len(LEG_NAMES), 3))
        feet = np.where((j >= 0)[:, None, None], legs.feet_b[jj] if len(legs.feet_b)
                        else carried, carried)
        return feet, have

    def leg_poses(self, legs: LegSamples, contacts: ContactSamples,
                  imu: ImuSamples | None) -> PoseSamples:
        """Return the leg-odometry poses at the joint samples (the IMU gives roll and pitch)."""
        stance_js = self.stance_before(contacts, legs.seq)
        # Over the rest and with the walk's plane no longer read, every row of both is NaN:
        # the IMU's kernel reads a row only where it has two numbers (robot/attitude.py).
        inert = ((not self.calibrate_at_rest or self._rest.phase == 2)
                 and not self._attitude.plane_needed)
        # the feet's attitude where the robot stands still at the start (IMU calibration)
        rest_js = (self._rest.update(legs.feet_b, stance_js) if self.calibrate_at_rest
                   else np.full((len(legs.seq), 2), np.nan))
        # the stance feet's attitude on level ground (the accelerometer's tilt while walking)
        plane_js = (stance_plane_rp(legs.feet_b, stance_js) if self._attitude.plane_needed
                    else np.full((len(legs.seq), 2), np.nan))
        if imu is not None:
            rest_imu, plane_imu = (None, None) if inert and _no_pair(self._rest_rp) and \
                _no_pair(self._plane_rp) else self._imu_rows(legs, imu, rest_js, plane_js)
            rp_imu = self._attitude.update(imu.t_ns, imu.gyro_rps, imu.accel_mps2, rest_imu,
                                           plane_imu)
            rp = _take_before(rp_imu, self._rp, _before(imu.seq, legs.seq))
            if rp is None:
                j = np.searchsorted(imu.seq, legs.seq, side="left") - 1
                rp = np.where((j >= 0)[:, None], rp_imu[np.maximum(j, 0)], self._rp)
            self._rp = rp_imu[-1].copy()
        else:
            rp = np.repeat(self._rp[None], len(legs.seq), 0)
        if len(rest_js):
            self._rest_rp = rest_js[-1].copy()
            self._plane_rp = plane_js[-1].copy()
        poses = self._odometry.update(legs.feet_b, stance_js, rp, self._relevel_js(legs, imu))
        return PoseSamples(legs.seq, legs.t_ns, poses)

    def _imu_rows(self, legs: LegSamples, imu: ImuSamples, rest_js: F64, plane_js: F64
                  ) -> tuple[F64, F64]:
        """Return the rest and plane attitudes of the joint sample before each IMU sample."""
        ks = _before(legs.seq, imu.seq)  # a few samples: lists instead of searchsorted
        rest_imu = _take_before(rest_js, self._rest_rp, ks)
        plane_imu = _take_before(plane_js, self._plane_rp, ks)
        if rest_imu is None or plane_imu is None:
            k = np.searchsorted(legs.seq, imu.seq, side="left") - 1
            rest_imu, plane_imu = (np.where((k >= 0)[:, None], js[np.maximum(k, 0)]
                                            if len(js) else carried, carried)
                                   for js, carried in ((rest_js, self._rest_rp),
                                                       (plane_js, self._plane_rp)))
        return rest_imu, plane_imu

    def _relevel_js(self, legs: LegSamples, imu: ImuSamples | None) -> F64:
        """Return per joint sample the attitude correction found since the previous one.

        The IMU sample where the walking estimate of the accelerometer's tilt first acts
        (:attr:`ImuAttitude.relevel_rad`) relevels the leg odometry before the next joint
        sample, which may come in a later segment (it is then carried).
        """
        out = np.full((len(legs.seq), 2), np.nan)
        if len(legs.seq) and not np.isnan(self._relevel[0]):  # from an earlier segment
            out[0] = self._relevel
            self._relevel = np.full(2, np.nan)
        relevel = self._attitude.relevel_rad
        if imu is not None and (len(relevel) > FEW or any(
                not math.isnan(v) for v in relevel[:, 0].tolist())):
            for k in np.flatnonzero(~np.isnan(relevel[:, 0])):
                j = int(np.searchsorted(legs.seq, imu.seq[k], side="right"))
                if j < len(legs.seq):
                    out[j] = self._attitude.relevel_rad[k]
                else:
                    self._relevel = self._attitude.relevel_rad[k].copy()
        return out

    def advance(self, samples: PoseSamples) -> SegmentPoses:
        """Return the segment's poses with their motion status; extend the trajectory."""
        pose_t, poses = samples.t_ns, samples.poses
        motion = self._motion_of_few(pose_t, poses) if 0 < len(pose_t) <= FEW else None
        if motion is None and len(pose_t):
            all_t = np.concatenate([np.array(self._hist_t, dtype=np.int64), pose_t])
            all_xy = np.concatenate([np.array(self._hist_xy, dtype=np.float64).reshape(-1, 2),
                                     poses[:, :2, 3]])
            motion = motion_status(speed_mps(all_t, all_xy)[len(self._hist_t):],
                                   self.max_speed_mps)
            # Kept: the samples of the last SPEED_HISTORY_NS and the one before them, which a
            # sample after a gap in the data measures its speed from (as in one segment).
            first = max(int(np.searchsorted(all_t, all_t[-1] - SPEED_HISTORY_NS,
                                            side="right")) - 1, 0)
            self._hist_t, self._hist_xy = all_t[first:].tolist(), all_xy[first:].tolist()
            self._hist_sorted = not any(b < a for a, b in zip(self._hist_t, self._hist_t[1:],
                                                              strict=False))
        elif motion is None:
            motion = np.zeros(0)
        if len(pose_t):
            self._traj_t.append(pose_t.copy())
            self._traj_p.append(poses[:, :3, 3].copy())
        return SegmentPoses(samples.seq, pose_t, poses, motion, self._pose, self._motion)

    def _motion_of_few(self, pose_t: I64, poses: F64) -> F64 | None:
        """Return the motion status of a few pose samples; keep the speed history.

        :func:`~aigtool.robot.observe.speed_mps` over the history and the new samples, and the
        history kept, as :meth:`advance` does for many, on lists: the same integer times, the
        same ``np.hypot`` and division (bit for bit, ``tests/test_fastpath.py``). None, with
        nothing changed, when the times are out of order (numpy's search then).
        """
        t_new = pose_t.tolist()
        hist_t, hist_xy = self._hist_t, self._hist_xy
        if not self._hist_sorted or (hist_t and t_new[0] < hist_t[-1]) or any(
                b < a for a, b in zip(t_new, t_new[1:], strict=False)):
            return None  # out of order: numpy's own search, in advance
        n0 = len(hist_t)
        hist_t.extend(t_new)  # the history grows in place, and loses its head below
        hist_xy.extend(poses[:, :2, 3].tolist())
        window_ns = int(0.5 * 1e9)  # speed_mps's window
        speed = []
        for k in range(n0, len(hist_t)):
            t = hist_t[k]
            j = max(bisect_right(hist_t, t - window_ns) - 1, 0)
            dt = (t - hist_t[j]) * 1e-9
            (x, y), (x0, y0) = hist_xy[k], hist_xy[j]
            speed.append(float(np.hypot(x - x0, y - y0)) / dt if dt > 0 else 0.0)
        motion = motion_status_of_few(speed, self.max_speed_mps)
        first = max(bisect_right(hist_t, hist_t[-1] - SPEED_HISTORY_NS) - 1, 0)
        del hist_t[:first], hist_xy[:first]
        return motion

    def carry_legs(self, legs: LegSamples, contacts: ContactSamples) -> None:
        """Keep the latest soles and the latest stance of each leg for the next segment."""
        if len(legs.seq):
            self.feet_b = legs.feet_b[-1].copy()
        if 0 < len(contacts.seq) <= FEW:
            n_legs = len(LEG_NAMES)
            for leg, st in zip(contacts.leg.tolist(), contacts.stance.tolist(), strict=True):
                if 0 <= leg < n_legs:
                    self.stance[leg] = st
        elif len(contacts.seq):
            for leg in range(len(LEG_NAMES)):
                sel = np.nonzero(contacts.leg == leg)[0]
                if len(sel):
                    self.stance[leg] = contacts.stance[sel[-1]]

    def finish(self, segment: SegmentPoses) -> None:
        """Keep the segment's latest pose and motion status for the next segment."""
        if len(segment.poses):
            self._pose = segment.poses[-1].copy()
            self._motion = float(segment.motion[-1])
