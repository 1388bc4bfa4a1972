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

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from aigtool.config import LEG_NAMES
from aigtool.ingest.records import FootForce, Record
from aigtool.robot.contact import ContactDetector, ScalarContacts
from aigtool.robot.posestate import ContactSamples

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.chunk.columns import FootColumns

__all__ = ["FEW", "after_last_liftoff", "detect_contacts"]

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
