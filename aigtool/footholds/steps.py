"""Steps: lift-off and touch-down per leg from the foot forces, and the step vector of Alg. 2.

A foot's stance comes from the pipeline's contact detector (:mod:`aigtool.robot.contact`:
hysteresis, the touch-down debounced). A lift-off is a stance sample followed by a swing
sample of the same leg; a touch-down the reverse. :func:`detect_steps` pairs every lift-off
with the next touch-down of that leg.

The step vector (s_x, s_y) of Alg. 2 comes from the body velocity over the gait cycle
(:class:`StepPlanner`): it is the body's xy displacement since this leg's previous lift-off --
over one gait cycle a foot moves exactly as far as the body, whatever the gait. A leg's first
step has no previous lift-off: it borrows the step vector of the latest step of any leg that
had one, and before any leg has completed a cycle it is zero (P_v = P_a; the foot map of 35 cm
still reaches 17.5 cm ahead). A leg that lifts again after the body moved less than half its
last step (a retry after a scan: the foot was set down and lifted again, docs/footholds.md)
keeps that last step. A fixed ``step_body_xy_m`` (``--step DX,DY``) replaces the rule: it
is given in the body's heading frame (x forward, y left, yaw only) and rotated into the world by
the body yaw at lift-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["RETRY_FRACTION", "StepPlanner", "Steps", "detect_steps", "nominal_position"]

RETRY_FRACTION = 0.5
"""A lift-off after less than this share of the leg's last step keeps that step (a retry)."""

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Steps:
    """Steps of all legs, sorted by lift-off time (then leg index).

    Attributes
    ----------
    leg : ndarray, shape (K,), int64
        Leg index (position in ``LEG_NAMES``).
    t_liftoff_ns : ndarray, shape (K,), int64
        Time of the first swing sample.
    t_touchdown_ns : ndarray, shape (K,), int64
        Time of the first stance sample after it; -1 when the log ends in swing.
    """

    leg: I64
    t_liftoff_ns: I64
    t_touchdown_ns: I64

    def __len__(self) -> int:
        return int(len(self.leg))


def detect_steps(t_ns: npt.ArrayLike, leg: npt.ArrayLike, stance: npt.ArrayLike,
                 n_legs: int = 6) -> Steps:
    """Return the steps (lift-off, touch-down) found in a stance series of all legs.

    Parameters
    ----------
    t_ns : array_like of int64, shape (M,)
        Sample times, in apply order (non-decreasing per leg).
    leg : array_like of int, shape (M,)
        Leg index of each sample, in ``[0, n_legs)``.
    stance : array_like of bool, shape (M,)
        Whether the foot was in stance (``|F|`` above the contact threshold).
    n_legs : int
        Number of legs.

    Notes
    -----
    A lift-off needs a stance sample of the same leg before it, as in the pipeline (whose
    stance state starts False): a series that starts in swing does not start with a lift-off.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    lg = np.asarray(leg, dtype=np.int64)
    st = np.asarray(stance, dtype=np.bool_)
    if not (t.shape == lg.shape == st.shape) or t.ndim != 1:
        raise ValueError(f"t_ns, leg and stance must be 1D of one length, got {t.shape}, "
                         f"{lg.shape}, {st.shape}")
    if len(lg) and (lg.min() < 0 or lg.max() >= n_legs):
        raise ValueError(f"leg indices must lie in [0, {n_legs}), got {lg.min()}..{lg.max()}")
    legs_out: list[I64] = []
    lift_out: list[I64] = []
    touch_out: list[I64] = []
    for k in range(n_legs):
        sel = np.flatnonzero(lg == k)
        s, tk = st[sel], t[sel]
        if len(s) < 2:
            continue
        lift = np.flatnonzero(s[:-1] & ~s[1:]) + 1
        touch = np.flatnonzero(~s[:-1] & s[1:]) + 1
        # the first touch-down after each lift-off
        j = np.searchsorted(touch, lift, side="right")
        td = np.where(j < len(touch), tk[touch[np.clip(j, 0, max(len(touch) - 1, 0))]]
                      if len(touch) else -1, -1)
        legs_out.append(np.full(len(lift), k, dtype=np.int64))
        lift_out.append(tk[lift])
        touch_out.append(np.asarray(td, dtype=np.int64))
    if not legs_out:
        empty = np.zeros(0, dtype=np.int64)
        return Steps(empty, empty.copy(), empty.copy())
    legs_a = np.concatenate(legs_out)
    lift_a = np.concatenate(lift_out)
    touch_a = np.concatenate(touch_out)
    order = np.lexsort((legs_a, lift_a))
    return Steps(legs_a[order], lift_a[order], touch_a[order])


def nominal_position(foot_world_m: npt.ArrayLike, step_xy_m: npt.ArrayLike) -> F64:
    """Return P_v = P_a + (s_x, s_y, 0) (Alg. 2), world frame, metres, shape (3,)."""
    p = np.asarray(foot_world_m, dtype=np.float64)
    s = np.asarray(step_xy_m, dtype=np.float64)
    if p.shape != (3,) or s.shape != (2,):
        raise ValueError(f"foot_world_m must be (3,) and step_xy_m (2,), got {p.shape}, "
                         f"{s.shape}")
    return np.array([p[0] + s[0], p[1] + s[1], p[2]])


def _yaw(body_pose: F64) -> float:
    return math.atan2(float(body_pose[1, 0]), float(body_pose[0, 0]))


class StepPlanner:
    """The step vector of every lift-off, from the body's motion (or a fixed body-frame step).

    Parameters
    ----------
    step_body_xy_m : (float, float), optional
        A fixed step (body heading frame: x forward, y left) instead of the gait-cycle rule.
    """

    def __init__(self, step_body_xy_m: npt.ArrayLike | None = None) -> None:
        self.step_body_xy_m = None if step_body_xy_m is None else \
            np.asarray(step_body_xy_m, dtype=np.float64).copy()
        if self.step_body_xy_m is not None and (self.step_body_xy_m.shape != (2,)
                                                or not np.isfinite(self.step_body_xy_m).all()):
            raise ValueError(f"step_body_xy_m must be 2 finite numbers, got {step_body_xy_m!r}")
        self._last_body_xy: dict[str, tuple[float, float]] = {}
        self._latest_step: tuple[float, float] | None = None
        self._leg_step: dict[str, tuple[float, float]] = {}

    def step(self, leg: str, body_pose: npt.ArrayLike) -> F64:
        """Return the step vector (world x, y, metres, shape (2,)) of `leg` lifting off now.

        Parameters
        ----------
        leg : str
            The lifting leg.
        body_pose : array_like, shape (4, 4)
            odom <- base_link at lift-off. Calls must come in time order.
        """
        pose = np.asarray(body_pose, dtype=np.float64)
        if pose.shape != (4, 4):
            raise ValueError(f"body_pose must be 4x4, got shape {pose.shape}")
        # on Python floats: the same subtractions and hypot as on the arrays, one array out
        x, y = pose[:2, 3].tolist()
        prev = self._last_body_xy.get(leg)
        self._last_body_xy[leg] = (x, y)
        if self.step_body_xy_m is not None:
            yaw = _yaw(pose)
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy = self.step_body_xy_m
            return np.array([c * dx - s * dy, s * dx + c * dy])
        if prev is not None:
            step = (x - prev[0], y - prev[1])
            # A leg lifting again with the body (nearly) where it was -- after a scan, or a
            # foot set down and lifted at once -- is the same step, not a short one.
            again = self._leg_step.get(leg)
            if again is not None and math.hypot(*step) < RETRY_FRACTION * math.hypot(*again):
                return np.array(again)
            self._latest_step = step
            self._leg_step[leg] = step
            return np.array(step)
        if self._latest_step is not None:
            return np.array(self._latest_step)
        return np.zeros(2)
