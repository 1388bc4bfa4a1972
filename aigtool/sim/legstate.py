"""The state of the closed-loop walk's legs: stances, swings, scans (docs/simulator.md).

The records :class:`aigtool.sim.closedloop.ClosedLoopWalk` keeps per leg, and the two it hands
to its caller (:class:`LiftEvent`, :class:`ScanSquare`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool.ingest.records import Record
from aigtool.sim.swing import Contact, SwingPlan, true_points

F64 = NDArray[np.float64]

__all__ = ["Focus", "LegState", "LiftEvent", "ScanSquare", "Stance", "Swing", "swing_true"]


@dataclass(frozen=True)
class LiftEvent:
    """Legs about to step: the records up to their lift-off and who lifts.

    Attributes
    ----------
    t_ns : int
        The lift-off sample (the first at which the lifting feet read no load).
    legs : tuple of str
        The lifting legs.
    records : list of Record
        Everything measured since the previous event, as the log holds it.
    retry : bool
        True when the legs lift again after a scan.
    """

    t_ns: int
    legs: tuple[str, ...]
    records: list[Record]
    retry: bool


@dataclass(frozen=True)
class ScanSquare:
    """A square the head is to sweep, in the robot's world estimate."""

    center_xy_m: F64
    size_m: float
    ground_z_m: float


@dataclass
class Stance:
    """A foot on the ground: where, since when, and how far it may slide."""


    foot_m: F64        # foothold (true, on the surface)
    body_xy_m: F64     # true body xy when it was taken
    cap_m: float       # how far it can slide on its level
    t_down_ns: int     # load starts
    t_up_ns: int | None = None  # load gone (the lift-off sample)


@dataclass
class Swing:
    """A foot in the air: the planned swing, its drift, and the contact it ends in."""


    plan: SwingPlan
    offset_m: F64
    drift_u: F64       # (K,) swing fractions of the drift samples
    drift_xy_m: F64    # (K, 2)
    tau_lo: float
    tau_td: float
    contact: Contact
    after: Stance


@dataclass
class LegState:
    """One leg: its stance, its swing if any, and its load history."""


    stance: Stance
    swing: Swing | None = None
    steps: int = 0     # swings done
    loads: list[tuple[int, int | None]] = field(default_factory=list)


@dataclass
class Focus:
    """A scan in progress: the head sweeps `square` from `start_ns` to `end_ns`."""


    start_ns: int
    end_ns: int
    square: ScanSquare
    pose_bel: F64      # the robot's pose estimate when it aims (4x4)


def swing_true(sw: Swing, u: F64) -> F64:
    """Return the commanded sole of swing `sw` in the true world at fractions `u`."""
    return true_points(sw.plan, u, sw.offset_m, sw.drift_xy_m, sw.drift_u)
