"""The body's speed along its path: rest, a smooth ramp up, cruise, a ramp down, rest.

:class:`SpeedProfile` gives the true arc length along the walked path as a function of time
(docs/simulator.md); the gait (:mod:`aigtool.sim.gait`) times every step from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

__all__ = ["SpeedProfile"]


@dataclass(frozen=True)
class SpeedProfile:
    """True arc length along the path as a function of time since the start (seconds)."""

    speed_mps: float
    rest_s: float
    ramp_s: float
    cruise_s: float

    @property
    def distance_m(self) -> float:
        """Return the distance walked."""
        return self.speed_mps * (self.cruise_s + self.ramp_s)

    @property
    def walk_end_s(self) -> float:
        """Return the time the body comes to rest."""
        return self.rest_s + 2 * self.ramp_s + self.cruise_s

    def evaluate(self, tau_s: F64) -> tuple[F64, F64, F64]:
        """Return arc length (m), speed (m/s) and acceleration (m/s^2) at times (s)."""
        v, tr, tc = self.speed_mps, self.ramp_s, self.cruise_s
        t = np.asarray(tau_s, dtype=np.float64) - self.rest_s
        s = np.zeros_like(t)
        sd = np.zeros_like(t)
        sdd = np.zeros_like(t)
        if tr <= 0.0:
            return s, sd, sdd
        w = math.pi / tr
        up = (t > 0) & (t <= tr)
        tu = t[up]
        s[up] = 0.5 * v * (tu - np.sin(w * tu) / w)
        sd[up] = 0.5 * v * (1 - np.cos(w * tu))
        sdd[up] = 0.5 * v * w * np.sin(w * tu)
        cruise = (t > tr) & (t <= tr + tc)
        s[cruise] = 0.5 * v * tr + v * (t[cruise] - tr)
        sd[cruise] = v
        down = (t > tr + tc) & (t < 2 * tr + tc)
        td = t[down] - tr - tc
        s[down] = 0.5 * v * tr + v * tc + v * td - 0.5 * v * (td - np.sin(w * td) / w)
        sd[down] = 0.5 * v * (1 + np.cos(w * td))
        sdd[down] = -0.5 * v * w * np.sin(w * td)
        after = t >= 2 * tr + tc
        s[after] = self.distance_m
        return s, sd, sdd

    def time_at(self, s_m: F64) -> F64:
        """Return the first time (s) at which the arc length reaches `s_m` (0 <= s <= distance)."""
        s_q = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, self.distance_m)
        n = max(int((self.walk_end_s - self.rest_s) * 1000) + 2, 2)
        grid = np.linspace(self.rest_s, self.walk_end_s, n)
        sg, _, _ = self.evaluate(grid)
        t = np.interp(s_q, sg, grid)
        # Newton on s(t) = s_q refines the table guess; speed is > 0 inside the walk.
        for _ in range(6):
            s_t, v_t, _ = self.evaluate(t)
            step = np.where(v_t > 1e-9, (s_q - s_t) / np.maximum(v_t, 1e-9), 0.0)
            t = np.clip(t + np.clip(step, -0.01, 0.01), self.rest_s, self.walk_end_s)
        t = np.where(s_q <= 0.0, self.rest_s, t)
        return np.where(s_q >= self.distance_m, self.walk_end_s, t)
