"""The seam between the map and its update: a cell-update model.

A :class:`CellModel` turns measurement batches into changes of the cell records of a window.
The map (:class:`~aigtool.grid.basemap.BaseMap`) owns the cells and scrolls them; the model
owns whatever it needs to compute the update (gains, tables, scratch buffers) and nothing of
the map. The paper's model is :class:`~aigtool.grid.integrate.Integrator` (name ``"aig"``,
eq. 1-3 with the fuzzy gains); another model implements the same three members.

The contract every model keeps, so that everything downstream reads any model's map unchanged
-- Alg. 1 (:mod:`aigtool.grid.elevation`), the global map, the foot environment maps and the
foothold search (Alg. 2):

* it writes into the one cell record :data:`~aigtool.grid.cells.CELL_DTYPE` of the window it
  is given, in place, and into no other memory of the map (the records live in the map's
  :class:`~aigtool.grid.blocks.BlockStore`; a model allocates a block before its first write
  into it, as the grid's ray gather and ``BlockStore.record`` do, and never writes block 0);
* ``occ`` stays in [0, 1], read as occupancy (Alg. 1 compares it with ``grid.occ_min``), and
  ``cred`` in [0, 1], read as how far the value can be trusted; a never-measured cell keeps
  ``OCC_INIT`` and credibility 0;
* every cell that received an observation gets ``count`` + 1 (saturating at 65535),
  ``t_last_ns`` = the batch time and ``sensor_mask |= 1 << kind``;
* batches are applied in order, and within a batch each cell receives at most one
  observation (a hit wins over a pass-through), as :mod:`aigtool.grid.raycast` gathers them;
* it is deterministic: the same cells, window and batches give the same bytes.

docs/grid.md ("Cell-update models") says the same for a newcomer.

Examples
--------
A model is used through the thin functions of :mod:`aigtool.grid.integrate`::

    bmap = BaseMap(cfg.grid)
    model = Integrator(gain_table(rules, qualities))
    stats = integrate_rays(bmap, model, origins_m, ends_m, kind=SENSOR_LASER, t_ns=t,
                           motion=0.0)
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from aigtool.grid.batches import Batches
from aigtool.grid.cells import Window

__all__ = ["CellModel"]


@runtime_checkable
class CellModel(Protocol):
    """A cell-update model: integrates measurement batches into a window of cell records.

    Attributes
    ----------
    name : str
        Short name of the model (``"aig"`` for the paper's), recorded with its parameters.
    """

    name: str

    def params(self) -> dict[str, Any]:
        """Return the model's parameters as a JSON-able dict (recorded in map.aig)."""
        ...  # pragma: no cover

    def integrate(self, blocks: Any, window: Window, batches: Batches
                  ) -> npt.NDArray[np.int64]:
        """Return (B, 3) int64 hits, free cells and clipped rays per batch, after applying them.

        Parameters
        ----------
        blocks : BlockStore
            The window's ring of cells in blocks (:mod:`aigtool.grid.blocks`), updated in place
            (see the module docstring's contract).
        window : Window
            Its geometry: origin, shape and cell sides.
        batches : Batches
            The batches, applied in order.
        """
        ...  # pragma: no cover
