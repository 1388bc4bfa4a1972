"""Foot contact from noisy force readings: hysteresis and debouncing (docs/robot.md).

A foot's force sensor reads a few newtons of noise while it swings and 30-60 N while it bears
the body. A single threshold on |F| turns every noise spike above it into a touch-down (and the
next reading into a lift-off): at 5 N of noise per axis, 15 N is crossed by 3 % of the readings
of a swinging foot (428 lift-offs for 171 true ones in a minute on the stairs).
:class:`ContactDetector` therefore

* uses two thresholds (hysteresis): a swinging foot touches down only when |F| exceeds
  ``contact_force_n`` (20 N); a standing foot lifts off only when |F| falls to
  ``release_force_n`` (12 N); between the two it keeps its state;
* debounces the touch-down: ``debounce_samples`` (2) readings in a row above the threshold,
  dated at the last of them. The lift-off is not debounced (``release_samples`` = 1): a
  standing foot carries 30-60 N, so noise alone does not bring it to 12 N, and a late lift-off
  would anchor the leg odometry on a foot that has begun to swing (measured: 2-sample
  debouncing of the lift-off triples the height error of a flat walk).

With one sample and equal thresholds it is the plain rule ``|F| > contact_force_n``. The
state (each leg's stance and its current runs) carries from one segment of readings to the
next, so a log fed in pieces gives the same contacts as in one piece.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["ContactDetector", "ScalarContacts", "force_norms"]

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]
B = NDArray[np.bool_]


def force_norms(forces_n: F64) -> F64:
    """Return the magnitudes |F| (N,) of force vectors (N, 3), the same way everywhere."""
    f = np.asarray(forces_n, dtype=np.float64).reshape(-1, 3)
    fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
    return np.sqrt(fx * fx + fy * fy + fz * fz)


def _runs(hit: B, carried: int) -> I64:
    """Return the length of the run of True ending at each element (`carried` before the first)."""
    n = hit.shape[0]
    idx = np.arange(n, dtype=np.int64)
    last_miss = np.maximum.accumulate(np.where(~hit, idx, -1)) if n else idx
    run = idx - last_miss
    return np.where(last_miss < 0, run + carried, run) * hit


class ContactDetector:
    """Stance of each foot from its force magnitudes, with hysteresis and debouncing.

    Parameters
    ----------
    contact_force_n : float
        A swinging foot touches down when |F| exceeds this.
    release_force_n : float
        A standing foot lifts off when |F| falls below this (at most `contact_force_n`).
    debounce_samples : int
        Readings in a row above `contact_force_n` before a touch-down (1: at once).
    n_legs : int
        Number of legs.
    release_samples : int
        Readings in a row at or below `release_force_n` before a lift-off (1: at once).

    Attributes
    ----------
    stance : ndarray of bool, shape (n_legs,)
        Each foot's stance after the last reading.
    run_on, run_off : ndarray of int64, shape (n_legs,)
        Each foot's readings in a row above `contact_force_n` (at or below
        `release_force_n`) at the end of the last reading, capped at `debounce_samples`
        (`release_samples`): with `stance`, all the state one segment carries to the next,
        which :class:`ScalarContacts` (the record-by-record path of a live feed) reads and
        writes back.
    """

    def __init__(self, contact_force_n: float, release_force_n: float,
                 debounce_samples: int, n_legs: int, release_samples: int = 1) -> None:
        self.contact_force_n = float(contact_force_n)
        self.release_force_n = float(min(release_force_n, contact_force_n))
        self.samples = max(int(debounce_samples), 1)
        self.release_samples = max(int(release_samples), 1)
        self.stance = np.zeros(n_legs, dtype=np.bool_)
        self.run_on = np.zeros(n_legs, dtype=np.int64)   # readings in a row above contact
        self.run_off = np.zeros(n_legs, dtype=np.int64)  # readings in a row below release

    def update(self, leg: I64, force_norm_n: F64) -> B:
        """Return the stance after each reading; readings of all legs in their record order."""
        leg = np.asarray(leg, dtype=np.int64)
        f = np.asarray(force_norm_n, dtype=np.float64)
        out = np.zeros(leg.shape[0], dtype=np.bool_)
        k, k_off = self.samples, self.release_samples
        for i in sorted(set(leg.tolist())):  # np.unique would import numpy.ma (~0.05 s)
            sel = np.flatnonzero(leg == i)
            fi = f[sel]
            on_hit = fi > self.contact_force_n
            off_hit = fi <= self.release_force_n
            run_on = _runs(on_hit, int(self.run_on[i]))
            run_off = _runs(off_hit, int(self.run_off[i]))
            # +1: touch-down confirmed here, 0: lift-off confirmed, -1: keep the state
            code = np.where(run_on >= k, 1, np.where(run_off >= k_off, 0, -1))
            pos = np.arange(sel.shape[0])
            last = np.maximum.accumulate(np.where(code >= 0, pos, -1))
            state = np.where(last >= 0, code[np.maximum(last, 0)] == 1, self.stance[i])
            out[sel] = state
            self.stance[i] = bool(state[-1])
            self.run_on[i] = min(int(run_on[-1]), k)
            self.run_off[i] = min(int(run_off[-1]), k_off)
        return out


class ScalarContacts:
    """A :class:`ContactDetector`'s state as Python lists, stepped one reading at a time.

    The same rule as :meth:`ContactDetector.update` (the same comparisons and capped runs),
    without numpy's per-call cost, for the few readings of one live feed
    (:mod:`aigtool.fastpath`); :meth:`store` writes the state back.
    """

    def __init__(self, detector: ContactDetector) -> None:
        self.k_on, self.k_off = detector.samples, detector.release_samples
        self.on_n, self.off_n = detector.contact_force_n, detector.release_force_n
        self.stance: list[bool] = detector.stance.tolist()
        self.run_on: list[int] = detector.run_on.tolist()
        self.run_off: list[int] = detector.run_off.tolist()

    def step(self, leg: int, force: Any) -> bool:
        """Return the stance of `leg` after the force reading `force` (x, y, z newtons)."""
        fx, fy, fz = float(force[0]), float(force[1]), float(force[2])
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        r_on = min(self.run_on[leg] + 1, self.k_on) if norm > self.on_n else 0
        r_off = min(self.run_off[leg] + 1, self.k_off) if norm <= self.off_n else 0
        self.run_on[leg], self.run_off[leg] = r_on, r_off
        if r_on >= self.k_on:
            self.stance[leg] = True
        elif r_off >= self.k_off:
            self.stance[leg] = False
        return self.stance[leg]

    def store(self, detector: ContactDetector) -> None:
        """Write the state back into the detector."""
        detector.stance[:] = self.stance
        detector.run_on[:] = self.run_on
        detector.run_off[:] = self.run_off
