"""The AIG's equations with constant gains: the ablation of the fuzzy rules (name ``constant``).

Eq. 1 and 2 of the AIG (docs/fuzzy-rules.md) for the observation o of each cell in a batch:
``occ' = (1 - k_in) occ + k_in o``, ``cred' = (1 - k_in) cred + k_in k_cred``, with k_in and
k_cred constants instead of the fuzzy gains of quality, motion, neighbourhood, count, age and
sensors. The defaults k_cred 0.6 and k_in 0.3 are those of the quick ablation that issue 13 of
the project reports (docs/models.md). Same DDA, same mark byte, same cell record as the AIG;
Alg. 1 uses the grid's ``occ_min``.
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

__all__ = ["ConstantGains"]


def _make_kernel(callee_digest: int) -> Any:
    """Return the cached constant-gain batch kernel (keyed on the raycast code, see ``_base``)."""

    @numba.njit(cache=True, nogil=True)
    def many(st, geom, res, is_foot, start, stop, origins, ends, soles,  # type: ignore[no-untyped-def]
             foot_height_m, kinds, t_ns, touched, stats, k_cred, k_in):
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
                obs = 0.0
                if mark[f] & 2:
                    obs = 1.0
                    hits += 1
                c.occ = (1.0 - k_in) * np.float64(c.occ) + k_in * obs
                c.cred = (1.0 - k_in) * np.float64(c.cred) + k_in * k_cred
                measured(c, mark, f, ti, bit)
            put_stats(stats, i, hits, n, n_clipped)
        return 0 * callee_digest, touched

    return many


_kernel = _make_kernel(code_digest(raycast, blocks))


@dataclass
class ConstantGains:
    """Eq. 1-2 with constant k_cred and k_in (see the module docstring)."""

    k_cred: float = 0.6
    k_in: float = 0.3
    name: str = "constant"

    def __post_init__(self) -> None:
        for label, k in (("k_cred", self.k_cred), ("k_in", self.k_in)):
            if not 0.0 <= k <= 1.0:
                raise ValueError(f"constant {label} must lie in [0, 1], got {k!r}")
        self._scratch = ModelScratch()

    occ_min = None
    """Alg. 1 uses the grid's configured occupancy threshold, as for the AIG."""

    def params(self) -> dict[str, Any]:
        """Return the model's parameters (recorded in map.aig)."""
        return {"k_cred": self.k_cred, "k_in": self.k_in}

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
            float(self.k_cred), float(self.k_in))
        return stats
