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

import math
from typing import TYPE_CHECKING

import numpy as np

from aigtool.robot.posestate import ContactSamples

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.chunk.columns import FootColumns
    from aigtool.robot.contact import ContactDetector

__all__ = ["FEW", "detect_contacts"]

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
    k_on, k_off = detector.samples, detector.release_samples
    on_n, off_n = detector.contact_force_n, detector.release_force_n
    stance = detector.stance.tolist()
    run_on = detector._run_on.tolist()  # the detector's carried runs
    run_off = detector._run_off.tolist()
    out = []
    for leg, force in zip(feet.leg, feet.force, strict=True):
        fx, fy, fz = float(force[0]), float(force[1]), float(force[2])
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        r_on = min(run_on[leg] + 1, k_on) if norm > on_n else 0
        r_off = min(run_off[leg] + 1, k_off) if norm <= off_n else 0
        run_on[leg], run_off[leg] = r_on, r_off
        if r_on >= k_on:
            stance[leg] = True
        elif r_off >= k_off:
            stance[leg] = False
        out.append(stance[leg])
    detector.stance[:] = stance
    detector._run_on[:] = run_on
    detector._run_off[:] = run_off
    return ContactSamples(np.asarray(feet.seq, dtype=np.int64),
                          np.asarray(feet.leg, dtype=np.int64),
                          np.asarray(out, dtype=np.bool_).reshape(-1),
                          np.asarray(feet.t, dtype=np.int64))
