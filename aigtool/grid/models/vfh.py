"""The VFH certainty grid (HIMM, Borenstein and Koren 1991) as a cell model (name ``vfh``).

Histogramic in-motion mapping: every cell holds a certainty value CV in 0..15; a reading adds
I+ = 3 to the cell of its hit and I- = -1 to every cell the beam passes through, clamped to
[CV_min, CV_max] = [0, 15]; a cell starts at 0. The batch gather is the grid's DDA with its
mark byte (one update per cell and message, a hit wins over a pass-through). HIMM's growth
rate operator (a 3 x 3 mask that raises a hit cell by its neighbours) is not part of this model.

Cell record (docs/models.md): ``occ = 0.5 + CV / 30`` (0.5 at CV 0: HIMM does not tell free
from unknown, both are 0), ``cred = CV / 15``. Alg. 1 counts a cell as surface from one
net hit, CV >= I+ (:attr:`Himm.occ_min`, half a CV step below occ 0.6); the credibility
threshold then decides its classification.
"""

from __future__ import annotations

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

__all__ = ["Himm"]


def _make_kernel(callee_digest: int) -> Any:
    """Return the cached HIMM batch kernel (keyed on the raycast code, see ``_base``)."""

    @numba.njit(cache=True, nogil=True)
    def many(st, geom, res, is_foot, start, stop, origins, ends, soles,  # type: ignore[no-untyped-def]
             foot_height_m, kinds, t_ns, touched, stats, inc, dec, cv_max):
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
                cv = 0
                if count > 0:
                    cv = int(round((np.float64(c.occ) - 0.5) * 2.0 * cv_max))
                if mark[f] & 2:
                    cv += inc
                    hits += 1
                else:
                    cv -= dec
                cv = min(max(cv, 0), cv_max)
                c.occ = 0.5 + 0.5 * cv / cv_max
                c.cred = cv / cv_max
                measured(c, mark, f, ti, bit)
            put_stats(stats, i, hits, n, n_clipped)
        return 0 * callee_digest, touched

    return many


_kernel = _make_kernel(code_digest(raycast, blocks))


@dataclass
class Himm:
    """The HIMM certainty update (see the module docstring); integers as in the paper."""

    increment: int = 3
    decrement: int = 1
    cv_max: int = 15
    name: str = "vfh"

    def __post_init__(self) -> None:
        if not (0 < self.increment <= self.cv_max and 0 <= self.decrement <= self.cv_max):
            raise ValueError("vfh needs 0 < increment <= cv_max and 0 <= decrement <= cv_max")
        self._scratch = ModelScratch()

    @property
    def occ_min(self) -> float:
        """Return Alg. 1's surface threshold: one net hit (CV >= increment), half a step below."""
        return 0.5 + 0.5 * (self.increment - 0.5) / self.cv_max

    def params(self) -> dict[str, Any]:
        """Return the model's parameters (recorded in map.aig)."""
        return {"increment": self.increment, "decrement": self.decrement, "cv_min": 0,
                "cv_max": self.cv_max}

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
            int(self.increment), int(self.decrement), int(self.cv_max))
        return stats
