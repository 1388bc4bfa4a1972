"""The readable reference of the paper's cell update: one batch, cell by cell, in plain Python.

:class:`~aigtool.grid.integrate.Integrator` computes the same update in a numba kernel laid out
for speed (a touched-cell list, neighbour codes, the ring buffer's flat indices, a gain memo).
This module states it as the paper does, on window-order arrays, so that a reader can check the
arithmetic and the tests can compare the kernel with it:

* :func:`batch_observations`: which cells one batch observes, from the per-ray traversal
  (:func:`~aigtool.grid.raycast.ray_cells`): each cell once, a hit wins over a pass-through;
* :func:`reference_update`: eq. 3 (the neighbourhood over the face neighbours inside the
  window), the meta inputs, the fuzzy gains, eq. 1-2 and the meta update, every read from the
  state before the batch.

Slow (a Python loop per cell): for tests and checks only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from aigtool.grid.cells import Window
from aigtool.grid.fuzzy.kernel import k_gains
from aigtool.grid.raycast import ray_cells

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.fuzzy.table import GainTable

__all__ = ["batch_observations", "reference_update"]

Cell = tuple[int, int, int]


def batch_observations(window: Window, origins_m: npt.ArrayLike, ends_m: npt.ArrayLike
                       ) -> dict[Cell, int]:
    """Return ``{cell index: obs}`` of one ray batch: 1 for a hit, 0 for a free cell.

    Each cell counts once; a hit wins over a pass-through, whatever the ray order.

    Examples
    --------
    >>> w = Window((-10, -10, -25), (20, 20, 50), (0.05, 0.05, 0.01))
    >>> obs = batch_observations(w, [[0.012, 0.013, 0.1555]], [[0.012, 0.013, 0.0555]])
    >>> obs[(0, 0, 5)], obs[(0, 0, 10)], (0, 0, 15) in obs
    (1, 0, False)
    """
    obs: dict[Cell, int] = {}
    origins = np.asarray(origins_m, dtype=np.float64).reshape(-1, 3)
    ends = np.asarray(ends_m, dtype=np.float64).reshape(-1, 3)
    for o, e in zip(origins, ends, strict=True):
        rc = ray_cells(o, e, window.resolution_m, window.origin_index, window.shape)
        for cell, hit in zip(map(tuple, rc.cells.tolist()), rc.hit.tolist(), strict=True):
            obs[cell] = max(obs.get(cell, 0), int(hit))
    return obs


def reference_update(state: Mapping[str, npt.NDArray[Any]], origin: Cell,
                     obs: Mapping[Cell, int], kind: int, t_ns: int, motion: float,
                     gains: GainTable) -> dict[str, npt.NDArray[Any]]:
    """Return the cell arrays after one batch, computed cell by cell in plain Python.

    Parameters
    ----------
    state : mapping of str to ndarray
        Window-order arrays ``occ``, ``cred``, ``count``, ``t_last_ns``, ``sensor_mask``
        (``BaseMap.window_array``) of a window starting at cell `origin`; not modified.
    origin : (int, int, int)
        Cell index of element ``[0, 0, 0]``.
    obs : mapping of cell index to int
        Each observed cell's observation, 0 (free) or 1 (hit) (:func:`batch_observations`).
    kind, t_ns, motion
        Sensor kind, time (ns) and motion status of the batch.
    gains : GainTable
        The gains, read with :func:`aigtool.grid.fuzzy.k_gains`.

    Returns
    -------
    dict of str to ndarray
        New arrays of the same names (copies).
    """
    occ = state["occ"].astype(np.float64)
    cred = state["cred"].astype(np.float64)
    shape = occ.shape
    out = {k: v.copy() for k, v in state.items()}
    for cell, o in sorted(obs.items()):
        i = tuple(c - oc for c, oc in zip(cell, origin, strict=True))
        # Eq. 3 over the face neighbours inside the window, d = 1.
        terms = []
        for axis in range(3):
            for step in (-1, 1):
                nb = list(i)
                nb[axis] += step
                if 0 <= nb[axis] < shape[axis]:
                    terms.append(abs(o - occ[tuple(nb)] * cred[tuple(nb)]))
        neigh = sum(terms) / len(terms) if terms else 0.0
        # The meta inputs of the gains, from the cell's record before the batch.
        count = int(state["count"][i])
        age_ms = 1e12 if count == 0 else max(0, t_ns - int(state["t_last_ns"][i])) / 1e6
        n_sensors = bin(int(state["sensor_mask"][i])).count("1")
        k_cred, k_in = k_gains(gains.kernel_args, kind, motion, neigh, count, age_ms, n_sensors)
        k_cred, k_in = min(max(k_cred, 0.0), 1.0), min(max(k_in, 0.0), 1.0)
        # Eq. 1 and 2.
        out["occ"][i] = (1 - k_in) * occ[i] + k_in * o
        out["cred"][i] = (1 - k_in) * cred[i] + k_in * k_cred
        out["count"][i] = min(count + 1, 65535)
        out["t_last_ns"][i] = t_ns
        out["sensor_mask"][i] |= 1 << kind
    return out
