"""A swinging foot carried out through the true terrain, and the outcome its contact gives.

The robot plans a swing in its own estimate of the world (leg odometry, ``odom``): from the
lift position P_a up to a clearance over the heights it believes lie along the way, across,
and down to the height it expects at the foothold P_p (:func:`plan_swing`). The leg carries
that trajectory out relative to its body, so in the true world the foot follows it shifted by
the odometry's error at lift-off (true minus believed P_a) and by the error that grows while
the foot swings (the stance feet slip, the body travels less than the robot believes). The
foot is a point; it meets the true terrain where it first enters it (:func:`execute_swing`),
and the outcome follows from that contact with a tolerance (docs/simulator.md, "Closed
loop"):

* ``stumble``: contact before the descent, or away from the foothold -- the swing strikes a
  riser or an obstacle; the elevator reflex lifts the foot over it and sets it down at the
  planned point, on the ground there.
* ``collision``: contact during the descent more than the tolerance above the planned height.
* ``early``: no ground within the tolerance below the planned height; the foot searches down
  to the ground under it (an early positive, paper IV).
* ``expected``: contact within the tolerance of the planned touch-down.

Pure numpy; the terrain is any object with a vectorised ``height(x, y)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from aigtool.sim.gait import smoothstep5

F64 = npt.NDArray[np.float64]

__all__ = ["OUTCOMES", "Contact", "SwingPlan", "execute_swing", "path_heights", "plan_swing",
           "swing_points", "true_points"]

OUTCOMES = ("expected", "collision", "stumble", "early")
"""The outcomes of a step, in the order the reports list them."""

LIFT_END_U = 0.3       # the foot rises during the first 30 % of the swing
MOVE_U = (0.2, 0.8)    # it moves across (quintic smooth step) in 20-80 %
DESCENT_U = 0.7        # and comes down in the last 30 %
SAMPLES = 160          # trajectory samples searched for the first contact
_BISECT = 30           # bisection steps that locate the contact between two samples
_PENETRATION_M = 1e-4  # a foot this far below the surface has met it
_AT_TARGET_M = 0.01    # a contact farther than this (xy) from the foothold is a stumble


class _Ground(Protocol):
    def height(self, x: npt.ArrayLike, y: npt.ArrayLike) -> F64: ...


@dataclass(frozen=True)
class SwingPlan:
    """A swing as the robot plans it, in its own world estimate (metres).

    Attributes
    ----------
    start_m, target_m : ndarray, shape (3,)
        P_a (the sole at lift-off) and P_p (the foothold, at the height expected there).
    top_z_m : float
        Height of the swing's apex.
    """

    start_m: F64
    target_m: F64
    top_z_m: float


def path_heights(elevation_m: F64 | None, origin_xy_m: F64 | None, cell_m: float,
                 start_m: F64, target_m: F64, n: int = 25) -> F64:
    """Return the believed heights along the straight line from `start_m` to `target_m`.

    The cells of a foot map (`elevation_m` (k, k), NaN = unknown, minimum corner `origin_xy_m`)
    under `n` points of the line; points outside the map or over unknown cells give nothing.
    Without a map, an empty array.
    """
    if elevation_m is None or origin_xy_m is None:
        return np.zeros(0)
    u = np.linspace(0.0, 1.0, n)
    xy = start_m[None, :2] + (target_m[:2] - start_m[:2])[None, :] * u[:, None]
    ij = np.floor((xy - origin_xy_m[None, :]) / cell_m).astype(np.int64)
    k = elevation_m.shape[0]
    inside = (ij >= 0).all(axis=1) & (ij < k).all(axis=1)
    h = elevation_m[ij[inside, 0], ij[inside, 1]]
    return np.asarray(h[np.isfinite(h)], dtype=np.float64)


def plan_swing(start_m: npt.ArrayLike, target_m: npt.ArrayLike, heights_m: npt.ArrayLike,
               clearance_m: float) -> SwingPlan:
    """Return the swing from `start_m` to `target_m` clearing `heights_m` by `clearance_m`.

    The apex lies `clearance_m` above the highest of the believed path heights, the start and
    the target.
    """
    s = np.asarray(start_m, dtype=np.float64).copy()
    t = np.asarray(target_m, dtype=np.float64).copy()
    h = np.asarray(heights_m, dtype=np.float64).ravel()
    top = max(float(s[2]), float(t[2]), float(h.max()) if h.size else -np.inf) + clearance_m
    return SwingPlan(s, t, top)


def swing_points(plan: SwingPlan, u: npt.ArrayLike) -> F64:
    """Return the planned sole positions (N, 3) at swing fractions `u` in [0, 1]."""
    uu = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    s, t = plan.start_m, plan.target_m
    m = smoothstep5((uu - MOVE_U[0]) / (MOVE_U[1] - MOVE_U[0]))[:, None]
    xy = s[None, :2] + (t[:2] - s[:2])[None, :] * m
    rise = s[2] + (plan.top_z_m - s[2]) * smoothstep5(uu / LIFT_END_U)
    fall = plan.top_z_m + (t[2] - plan.top_z_m) * smoothstep5((uu - DESCENT_U)
                                                              / (1.0 - DESCENT_U))
    z = np.where(uu < LIFT_END_U, rise, np.where(uu > DESCENT_U, fall, plan.top_z_m))
    return np.column_stack([xy, z])


@dataclass(frozen=True)
class Contact:
    """How a swing ended in the true terrain (world frame, metres).

    Attributes
    ----------
    outcome : str
        One of :data:`OUTCOMES`.
    u : float
        Swing fraction at the contact (1 when the foot found no ground before the end).
    foot_m : ndarray, shape (3,)
        Where the sole stands afterwards, on the surface.
    planned_m : ndarray, shape (3,)
        The planned touch-down carried into the true world.
    dz_m : float
        Height of the ground met minus the planned height (stumble: at the stop).
    """

    outcome: str
    u: float
    foot_m: F64
    planned_m: F64
    dz_m: float


def true_points(plan: SwingPlan, u: F64, offset_m: F64, drift: F64, u_drift: F64) -> F64:
    """Return the planned points at `u` shifted by `offset_m` and the drift (K, 2) at `u_drift`."""
    p = swing_points(plan, u) + offset_m[None, :]
    p[:, 0] += np.interp(u, u_drift, drift[:, 0])
    p[:, 1] += np.interp(u, u_drift, drift[:, 1])
    return p


def execute_swing(terrain: _Ground, plan: SwingPlan, offset_m: npt.ArrayLike,
                  drift_xy_m: npt.ArrayLike | None = None, *, tolerance_m: float = 0.02
                  ) -> Contact:
    """Return the contact of a planned swing carried out in the true terrain.

    Parameters
    ----------
    terrain
        The true ground (``height(x, y)``).
    plan : SwingPlan
        The swing in the robot's estimate.
    offset_m : (3,)
        True minus believed sole at lift-off.
    drift_xy_m : array_like, shape (K, 2), optional
        The odometry's error growing during the swing, at K evenly spaced swing fractions
        from 0 to 1 (added to the true trajectory); None = none.
    tolerance_m : float
        The contact height tolerance of "as expected".
    """
    off = np.asarray(offset_m, dtype=np.float64)
    drift = np.zeros((2, 2)) if drift_xy_m is None else np.asarray(drift_xy_m, dtype=np.float64)
    u_drift = np.linspace(0.0, 1.0, drift.shape[0])
    planned = true_points(plan, np.ones(1), off, drift, u_drift)[0]

    def below(u: F64) -> npt.NDArray[np.bool_]:
        p = true_points(plan, u, off, drift, u_drift)
        return np.asarray(p[:, 2] < terrain.height(p[:, 0], p[:, 1]) - _PENETRATION_M)

    u = np.linspace(0.0, 1.0, SAMPLES + 1)
    inside = below(u)
    inside[0] = False  # the sole stands on the ground at lift-off
    hit = np.flatnonzero(inside)
    if hit.size == 0:
        end = planned.copy()
        ground = float(terrain.height(end[:1], end[1:2])[0])
        dz = ground - float(planned[2])
        end[2] = ground
        return Contact("expected" if dz >= -tolerance_m else "early", 1.0, end, planned, dz)
    lo, hi = float(u[hit[0] - 1]), float(u[hit[0]])
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        if below(np.array([mid]))[0]:
            hi = mid
        else:
            lo = mid
    free = true_points(plan, np.array([lo]), off, drift, u_drift)[0]
    ground = float(terrain.height(free[:1], free[1:2])[0])
    foot = np.array([free[0], free[1], ground])
    near = float(np.hypot(free[0] - planned[0], free[1] - planned[1])) <= _AT_TARGET_M
    if lo < DESCENT_U or not near:
        # The elevator reflex: the leg lifts over what it struck and sets the foot down at
        # the planned point, on whatever ground is there.
        hit_pt = true_points(plan, np.array([hi]), off, drift, u_drift)[0]
        dz = float(terrain.height(hit_pt[:1], hit_pt[1:2])[0]) - float(planned[2])
        end = planned.copy()
        end[2] = float(terrain.height(end[:1], end[1:2])[0])
        return Contact("stumble", lo, end, planned, dz)
    dz = ground - float(planned[2])
    return Contact("collision" if dz > tolerance_m else "expected", lo, foot, planned, dz)
