"""The measurement batches of one segment, as columns in record order for the grid.

Every measurement of a segment becomes one batch (a run of rays from one origin, or one foot
contact); :meth:`Batches.table` sorts them by their record's position in the segment, the order
in which ``aigtool.grid.integrate.integrate_batches`` applies them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.grid.fuzzy import SENSOR_FOOT

__all__ = ["Batches"]

F64 = NDArray[np.float64]


class Batches:
    """The measurement batches of one segment, gathered as arrays and sorted by record order."""

    def __init__(self) -> None:
        self.parts: list[dict[str, Any]] = []
        self.origins: list[F64] = []
        self.ends: list[F64] = []
        self.n_rays = 0

    def add_rays(self, seq: NDArray[np.int64], kind: NDArray[np.int64], t_ns: NDArray[np.int64],
                 motion: F64, origins: F64, ends: F64, rays_per_batch: NDArray[np.int64]) -> None:
        """Add ray batches; batch i owns the next rays_per_batch[i] rows of origins/ends."""
        stop = self.n_rays + np.cumsum(rays_per_batch)
        start = stop - rays_per_batch
        self.n_rays = int(stop[-1]) if len(stop) else self.n_rays
        self.origins.append(origins)
        self.ends.append(ends)
        n = len(seq)
        self.parts.append({"seq": seq, "kind": kind, "t": t_ns, "motion": motion,
                           "is_foot": np.zeros(n, dtype=np.bool_), "start": start, "stop": stop,
                           "sole": np.zeros((n, 3)), "height": np.zeros(n)})

    def add_feet(self, seq: NDArray[np.int64], t_ns: NDArray[np.int64], soles: F64,
                 heights: F64, motion: F64) -> None:
        """Add foot-contact batches."""
        n = len(seq)
        zeros = np.zeros(n, dtype=np.int64)
        self.parts.append({"seq": seq, "kind": np.full(n, SENSOR_FOOT), "t": t_ns,
                           "motion": motion, "is_foot": np.ones(n, dtype=np.bool_),
                           "start": zeros, "stop": zeros, "sole": soles, "height": heights})

    def table(self) -> dict[str, Any]:
        """Return every batch as columns sorted by record position (one batch per record)."""
        keys = ("seq", "kind", "t", "motion", "is_foot", "start", "stop", "sole", "height")
        dtypes = (np.int64, np.int64, np.int64, np.float64, np.bool_, np.int64, np.int64,
                  np.float64, np.float64)
        if self.parts:
            cols = {k: np.concatenate([np.asarray(p[k], dtype=d) for p in self.parts])
                    for k, d in zip(keys, dtypes, strict=True)}
        else:
            cols = {k: np.zeros((0, 3) if k == "sole" else 0, dtype=d)
                    for k, d in zip(keys, dtypes, strict=True)}
        order = np.argsort(cols["seq"], kind="stable")
        out = {k: np.ascontiguousarray(v[order]) for k, v in cols.items()}
        out["origins"] = np.concatenate(self.origins) if self.origins else np.zeros((0, 3))
        out["ends"] = np.concatenate(self.ends) if self.ends else np.zeros((0, 3))
        return out
