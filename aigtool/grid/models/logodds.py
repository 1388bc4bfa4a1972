"""OctoMap's log-odds occupancy update as a cell model of the grid (name ``logodds``).

Per cell and batch (one sensor message = one scan): ``L += l_hit`` for the hit cell, ``L +=
l_miss`` for a cell the beam passes through, clamped to ``[logit(clamp_min),
logit(clamp_max)]``; ``L = 0`` (P = 0.5) before the first measurement. The defaults are
OctoMap's (``AbstractOccupancyOcTree`` constructor): P(hit) 0.7, P(miss) 0.4, clamping 0.1192
and 0.971, occupied at 0.5. The batch gather is the grid's DDA with its mark byte, so every
cell is updated at most once per scan and a hit wins over a pass-through (OctoMap's
``computeUpdate`` removes the occupied cells from the free set).

Cell record (docs/models.md): ``occ`` = P = sigmoid(L) (OctoMap's ``getOccupancy``),
``cred`` = L / logit(clamp_max) for L >= 0 and L / logit(clamp_min) below: the share of the
way to the clamping bound, where OctoMap calls a node stable and stops updating it. Alg. 1
counts a cell as surface when P > 0.5 (:attr:`LogOdds.occ_min`: just above 0.5, so that a
never-measured cell at P = 0.5 is no surface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid import blocks, raycast
from aigtool.grid.models._base import (
    ModelScratch,
    batch_arrays,
    batch_index,
    code_digest,
    measured,
    put_stats,
    window_arrays,
)
from aigtool.grid.raycast import FLAT_MASK, gather_foot, gather_rays

__all__ = ["LogOdds", "logit"]


def logit(p: float) -> float:
    """Return the log-odds ``log(p / (1 - p))`` of a probability in (0, 1)."""
    return math.log(p / (1.0 - p))


def _make_kernel(callee_digest: int) -> Any:
    """Return the cached log-odds batch kernel (keyed on the raycast code, see ``_base``)."""

    @numba.njit(cache=True, nogil=True)
    def many(st, geom, res, is_foot, start, stop, origins, ends, soles,  # type: ignore[no-untyped-def]
             foot_height_m, kinds, t_ns, touched, stats, l_hit, l_miss, l_min, l_max):
        for i in range(is_foot.shape[0]):
            if is_foot[i]:
                n, n_clipped, touched = gather_foot(st, geom, res, soles[i],
                                                     foot_height_m[i], touched, 0)
            else:
                n, n_clipped, touched = gather_rays(st, geom, res, origins[start[i]:stop[i]],
                                                     ends[start[i]:stop[i]], touched, 0)
            cells, mark = st[0], st[1]
            ti = batch_index(st, t_ns[i])
            hits = 0
            bit = np.int64(1) << kinds[i]
            for j in range(n):
                f = touched[j] & FLAT_MASK
                c = cells[f]
                count = np.int64(c.count)
                if count == 0:
                    lo = 0.0
                else:
                    p = min(max(np.float64(c.occ), 1e-7), 1.0 - 1e-7)
                    lo = math.log(p / (1.0 - p))
                if mark[f] & 2:
                    lo += l_hit
                    hits += 1
                else:
                    lo += l_miss
                lo = min(max(lo, l_min), l_max)
                c.occ = 1.0 / (1.0 + math.exp(-lo))
                c.cred = lo / l_max if lo >= 0.0 else lo / l_min
                measured(c, mark, f, ti, bit)
            put_stats(stats, i, hits, n, n_clipped)
        return 0 * callee_digest, touched

    return many


_kernel = _make_kernel(code_digest(raycast, blocks))


@dataclass
class LogOdds:
    """OctoMap's log-odds update (see the module docstring); parameters are probabilities."""

    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.1192
    clamp_max: float = 0.971
    occupancy_threshold: float = 0.5
    name: str = "logodds"

    def __post_init__(self) -> None:
        for label, p in (("prob_hit", self.prob_hit), ("prob_miss", self.prob_miss),
                         ("clamp_min", self.clamp_min), ("clamp_max", self.clamp_max),
                         ("occupancy_threshold", self.occupancy_threshold)):
            if not 0.0 < p < 1.0:
                raise ValueError(f"logodds {label} must lie in (0, 1), got {p!r}")
        if not self.clamp_min < 0.5 < self.clamp_max:
            raise ValueError("logodds needs clamp_min < 0.5 < clamp_max")
        self._scratch = ModelScratch()

    @property
    def occ_min(self) -> float:
        """Return the occupancy Alg. 1 needs: just above the occupancy threshold (P > 0.5)."""
        return float(np.nextafter(self.occupancy_threshold, 1.0))

    def params(self) -> dict[str, Any]:
        """Return the model's parameters (recorded in map.aig)."""
        return {"prob_hit": self.prob_hit, "prob_miss": self.prob_miss,
                "clamp_min": self.clamp_min, "clamp_max": self.clamp_max,
                "occupancy_threshold": self.occupancy_threshold}

    def integrate(self, cells: Any, window: Any, batches: Any) -> npt.NDArray[np.int64]:
        """Return (B, 3) hits, free cells and clipped rays, updating the BlockStore `cells`."""
        geom, res = window_arrays(window)
        arrays = batch_arrays(batches)
        stats = np.zeros((arrays[0].shape[0], 3), dtype=np.int64)
        if stats.shape[0] == 0:
            return stats
        cells.check(window)
        is_foot, start, stop, origins, ends, soles, heights, kinds, t_ns, _ = arrays
        _, self._scratch.touched = _kernel(
            cells.args(), geom, res, is_foot, start, stop,
            origins, ends, soles, heights, kinds, t_ns, self._scratch.touched, stats,
            logit(self.prob_hit), logit(self.prob_miss), logit(self.clamp_min),
            logit(self.clamp_max))
        return stats
