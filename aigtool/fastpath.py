"""Record-by-record paths for the few records of one live feed, equal to the vectorised ones.

A live session feeds the pipeline a frame or two at a time (docs/live.md), and the stages,
vectorised for the chunks of a build, then spend most of their time in numpy's per-call
overhead: a dozen numpy calls per leg for the six force readings of one foot frame. The
functions here do the same work on Python floats for a few records. They give the same
results bit for bit (tested against the vectorised stages on random inputs,
``tests/test_fastpath.py``): the same IEEE operations in the same order, comparisons and
integer counts. The pipeline takes them for chunks of at most :data:`FEW` records
(docs/performance.md, "Live: where the latency goes").
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from aigtool.chunk.measure import LiftOff
from aigtool.config import LEG_NAMES
from aigtool.ingest.records import FootForce, Record
from aigtool.robot.contact import ContactDetector, ScalarContacts
from aigtool.robot.posestate import ContactSamples

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.chunk.batches import Batches
    from aigtool.chunk.columns import FootColumns
    from aigtool.chunk.measure import Measurements
    from aigtool.robot.posestate import LegSamples, PoseState, SegmentPoses

__all__ = ["FEW", "after_last_liftoff", "batch_table", "detect_contacts", "foot_batches"]

FEW = 32
"""Up to this many records of a kind a stage takes its record-by-record path."""


def detect_contacts(feet: FootColumns, detector: ContactDetector) -> ContactSamples:
    """Return ``feet.detect(detector)``'s contact samples, reading by reading; update `detector`.

    The hysteresis and debouncing of :class:`~aigtool.robot.contact.ContactDetector` on each
    force reading in record order: |F| as ``sqrt(fx * fx + fy * fy + fz * fz)``
    (:func:`~aigtool.robot.contact.force_norms`); a run of readings above the contact force
    (below the release force) kept up to the number of samples that confirms a touch-down
    (lift-off), which is all the vectorised form carries from one segment to the next; a
    confirmed touch-down before a confirmed lift-off.
    """
    state = ScalarContacts(detector)
    step = state.step
    out = [step(leg, force) for leg, force in zip(feet.leg, feet.force, strict=True)]
    state.store(detector)
    return ContactSamples(np.asarray(feet.seq, dtype=np.int64),
                          np.asarray(feet.leg, dtype=np.int64),
                          np.asarray(out, dtype=np.bool_).reshape(-1),
                          np.asarray(feet.t, dtype=np.int64))


def after_last_liftoff(records: Sequence[Record], detector: ContactDetector) -> int:
    """Return the position just after the last force reading of `records` that lifts a foot off.

    0 when none does. `records` are in apply order; `detector` is the pipeline's, as it stands
    before them (it is not changed). A lift-off is a reading after which a foot in stance is
    no longer; whether the pipeline then has the pose and soles to decide on is not looked at,
    so the position may lie after a lift-off the footholds stage does not see.
    """
    state = ScalarContacts(detector)
    legs = {name: i for i, name in enumerate(LEG_NAMES)}
    end = 0
    for pos, rec in enumerate(records):
        if type(rec) is FootForce:
            leg = legs.get(rec.leg)
            if leg is not None:
                was = state.stance[leg]
                if not state.step(leg, rec.force_n) and was:
                    end = pos + 1
    return end


_TABLE_KEYS = ("seq", "kind", "t", "motion", "is_foot", "start", "stop", "sole", "height")
_TABLE_DTYPES = (np.int64, np.int64, np.int64, np.float64, np.bool_, np.int64, np.int64,
                 np.float64, np.float64)


def batch_table(batches: Batches) -> dict[str, Any]:
    """Return ``batches.table()``: the same columns, without the sort when none is needed.

    The batches of a feed of a few frames mostly come in record order already (the foot
    contacts of one foot frame): then the stable sort by record position keeps them as they
    are, and the columns are the parts joined (a copy each, as the sort's gather is).
    Otherwise, or for many parts, ``batches.table()`` itself.
    """
    parts = batches.parts
    if not parts or len(parts) > 4:
        return batches.table()
    seqs = [x for p in parts for x in np.asarray(p["seq"]).tolist()]
    if len(seqs) > FEW or any(b < a for a, b in zip(seqs, seqs[1:], strict=False)):
        return batches.table()
    if len(parts) == 1:
        out = {k: np.array(parts[0][k], dtype=d) for k, d in zip(_TABLE_KEYS, _TABLE_DTYPES,
                                                                 strict=True)}
    else:
        out = {k: np.concatenate([np.asarray(p[k], dtype=d) for p in parts])
               for k, d in zip(_TABLE_KEYS, _TABLE_DTYPES, strict=True)}
    out["origins"] = np.concatenate(batches.origins) if batches.origins else np.zeros((0, 3))
    out["ends"] = np.concatenate(batches.ends) if batches.ends else np.zeros((0, 3))
    return out


def foot_batches(measure: Measurements, contacts: ContactSamples, legs: LegSamples,
                 state: PoseState, poses: SegmentPoses, batches: Batches
                 ) -> list[tuple[int, LiftOff]]:
    """Return ``measure.foot_contacts(...)``'s lift-offs for a few readings; the same batches.

    The soles come from the same lookups and ``np.einsum`` (whose sums are its own); the
    counts, the readings used and the lift-offs are picked on lists instead of with a dozen
    boolean array operations. When every reading follows a joint sample and a pose of the
    segment (a live foot frame after its control tick's joint sample), or the segment has
    none and the carried ones stand (the readings after a feed's last lift-off), the stance
    before each reading, the sole and the pose are looked up on lists and taken with one index
    each.
    """
    counts = measure.counts["foot"]
    ff_seq, ff_leg, stance, ff_t = contacts.seq, contacts.leg, contacts.stance, contacts.t_ns
    n = len(ff_seq)
    seqs, leg, st = ff_seq.tolist(), ff_leg.tolist(), stance.tolist()
    n_legs = len(LEG_NAMES)
    if not all(0 <= k < n_legs for k in leg):
        return _foot_batches(measure, contacts, legs, state, poses, batches)
    # the sole and the pose of each reading: those of the segment before it, or the carried
    # ones when the segment has none (the readings after a feed's last lift-off)
    if len(legs.seq):
        js_legs = _after_each(legs.seq, seqs)
        sole_b = None if js_legs is None else legs.feet_b[js_legs, leg]
    else:
        sole_b = None if state.feet_b is None else state.feet_b[leg]
    if len(poses.seq):
        js_pose = _after_each(poses.seq, seqs)
        pose, motion = (None, None) if js_pose is None else \
            (poses.poses[js_pose], poses.motion[js_pose])
    elif poses.carried_pose is not None:
        pose = np.repeat(poses.carried_pose[None], n, 0)
        motion = np.full(n, poses.carried_motion, dtype=np.float64)
    else:
        pose = motion = None
    if sole_b is None or pose is None or motion is None:
        return _foot_batches(measure, contacts, legs, state, poses, batches)
    counts.messages += n
    cur = state.stance.tolist()  # state.previous_stance, on lists
    prev = []
    for k, s_k in zip(leg, st, strict=True):
        prev.append(cur[k])
        cur[k] = s_k
    sole_w = np.einsum("nij,nj->ni", pose[:, :3, :3], sole_b) + pose[:, :3, 3]
    use = [k for k in range(n) if st[k]]
    counts.readings += len(use)
    foot_h = measure.cfg.sensors.foot.foot_height_m
    if len(use) == n:
        batches.add_feet(ff_seq.copy(), ff_t.copy(), sole_w, np.full(n, foot_h), motion)
    else:
        batches.add_feet(ff_seq[use], ff_t[use], sole_w[use], np.full(len(use), foot_h),
                         motion[use])
    lift = [k for k in range(n) if prev[k] and not st[k]]
    if not lift:
        return []
    ts = ff_t.tolist()
    return [(seqs[i], LiftOff(ts[i], LEG_NAMES[leg[i]], sole_w[i].copy(), pose[i].copy()))
            for i in lift]


def _after_each(seq: NDArray[np.int64], seqs: list[int]) -> list[int] | None:
    """Return the index of the last entry of `seq` before each of `seqs`; None if one has none.

    ``np.searchsorted(seq, seqs, side="left") - 1`` on lists, for a few of each (None, too,
    when `seq` is longer than :data:`FEW`).
    """
    if not len(seq) or len(seq) > FEW:
        return None
    s = seq.tolist()
    out = [bisect_left(s, x) - 1 for x in seqs]
    return out if all(j >= 0 for j in out) else None


def _foot_batches(measure: Measurements, contacts: ContactSamples, legs: LegSamples,
                  state: PoseState, poses: SegmentPoses, batches: Batches
                  ) -> list[tuple[int, LiftOff]]:
    """Return :func:`foot_batches`'s result where a reading may lack a sole or a pose."""
    counts = measure.counts["foot"]
    ff_seq, ff_leg, stance, ff_t = contacts.seq, contacts.leg, contacts.stance, contacts.t_ns
    n = len(ff_seq)
    counts.messages += n
    prev = state.previous_stance(contacts).tolist()
    feet, have_js = state.feet_before(legs, ff_seq)
    sole_b = feet[np.arange(n), ff_leg]
    pose, motion, have_pose = poses.latest(ff_seq)
    sole_w = np.einsum("nij,nj->ni", pose[:, :3, :3], sole_b) + pose[:, :3, 3]
    st, hj, hp = stance.tolist(), have_js.tolist(), have_pose.tolist()
    counts.readings += sum(st)
    counts.dropped_no_geometry += sum(1 for s, h in zip(st, hj, strict=True) if s and not h)
    counts.dropped_no_pose += sum(1 for s, h, p in zip(st, hj, hp, strict=True)
                                  if s and h and not p)
    use = [k for k in range(n) if st[k] and hj[k] and hp[k]]
    foot_h = measure.cfg.sensors.foot.foot_height_m
    batches.add_feet(ff_seq[use], ff_t[use], sole_w[use], np.full(len(use), foot_h),
                     motion[use])
    lift = [k for k in range(n) if prev[k] and not st[k] and hj[k] and hp[k]]
    if not lift:
        return []
    seqs, ts, leg = ff_seq.tolist(), ff_t.tolist(), ff_leg.tolist()
    return [(seqs[i], LiftOff(ts[i], LEG_NAMES[leg[i]], sole_w[i].copy(), pose[i].copy()))
            for i in lift]
