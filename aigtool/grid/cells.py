"""The cell record of the base map, its initial values, and the geometry of a window of cells.

This module is the data of the 3D grid apart from every algorithm that walks it: the ray
update (:mod:`aigtool.grid.integrate`, or any other :class:`~aigtool.grid.model.CellModel`),
Alg. 1 (:mod:`aigtool.grid.elevation`) and the scrolling ring buffer
(:mod:`aigtool.grid.basemap`) all read and write the same cells, whose values are

============== ======= ============= ====================================================
field          dtype   initial       meaning
============== ======= ============= ====================================================
``t_last_ns``   int64   ``T_NEVER_NS`` time of the last measurement
``occ``         float32 ``OCC_INIT``   occupancy in [0, 1]
``cred``        float32 0              credibility in [0, 1]
``count``       uint16  0              measurements so far (saturates at 65535)
``sensor_mask`` uint8   0              bit ``1 << kind`` for every contributing sensor kind
============== ======= ============= ====================================================

(:data:`CELL_VALUES_DTYPE`, what dense copies and ``map.aig`` hold). The store keeps them in
the 15-byte record :data:`CELL_DTYPE`: a time of last measurement is always the time of some
batch, so a cell holds ``t_idx``, a uint32 index into its store's table of batch times (int64,
exact by construction; index 0 is ``T_NEVER_NS``), in place of the int64 (docs/storage.md, "The
cell record").

A window covers the cell indices ``[ox, ox + nx) x [oy, oy + ny) x [oz, oz + nz)``; cell
``(gx, gy, gz)`` lives in the storage slot ``(gx mod nx, gy mod ny, gz mod nz)`` of a ring of
``(nx, ny, nz)`` slots, stored in blocks (:mod:`aigtool.grid.blocks`; docs/grid.md, "Ring
buffer and scrolling").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from aigtool import sensors

__all__ = ["CELL_DTYPE", "CELL_LAYERS", "CELL_VALUES_DTYPE", "FRESH_CELL", "N_SENSOR_KINDS",
           "OCC_INIT", "SENSOR_FOOT", "SENSOR_IR", "SENSOR_LASER", "SENSOR_SCANNER", "T_NEVER_NS",
           "CellGrid", "Window"]

# The sensor kinds of the grid, from the one registry (aigtool/sensors.py): a batch's kind
# selects its quality in the gain table, and a cell's ``sensor_mask`` holds bit ``1 << kind``
# of every kind that contributed to it. Plain ints: the compiled kernels read them as constants.
SENSOR_LASER = int(sensors.LASER)
SENSOR_IR = int(sensors.IR)
SENSOR_FOOT = int(sensors.FOOT)
SENSOR_SCANNER = int(sensors.SCANNER)
N_SENSOR_KINDS = int(sensors.N_SENSOR_KINDS)

T_NEVER_NS = np.int64(np.iinfo(np.int64).min)
"""Time of last measurement of a cell (or column) that was never measured."""

OCC_INIT = 0.5
"""Occupancy of a cell that was never measured."""

CELL_LAYERS: tuple[tuple[str, type, Any], ...] = (
    ("occ", np.float32, OCC_INIT),
    ("cred", np.float32, 0.0),
    ("count", np.uint16, 0),
    ("t_last_ns", np.int64, T_NEVER_NS),
    ("sensor_mask", np.uint8, 0),
)
"""``(name, dtype, initial value)`` of every cell field, in the canonical layer order of a map
file (which is not the record's field order)."""

CELL_DTYPE = np.dtype([("t_idx", "<u4"), ("occ", "<f4"), ("cred", "<f4"), ("count", "<u2"),
                       ("sensor_mask", "u1")])
"""The packed 15-byte cell record of the store: ``t_idx`` indexes the store's table of batch
times (0 = never measured); field order chosen for the kernels, not the layer order."""

CELL_VALUES_DTYPE = np.dtype([("t_last_ns", "<i8"), ("occ", "<f4"), ("cred", "<f4"),
                              ("count", "<u2"), ("sensor_mask", "u1")])
"""The 19-byte record of a cell's values (the time itself in place of its index): the dtype of
the dense copies (``BaseMap.cells``, ``BaseMap.edit``)."""

FRESH_CELL = np.array((0, OCC_INIT, 0.0, 0, 0), dtype=CELL_DTYPE)
"""A never-measured cell, as a 0-d record array of :data:`CELL_DTYPE`."""


@dataclass(frozen=True)
class Window:
    """The geometry of a window of cells: where it starts, its size, the cell sides.

    Attributes
    ----------
    origin_index : (int, int, int)
        Cell index (gx, gy, gz) of the window's lower corner.
    shape : (int, int, int)
        Size in cells (nx, ny, nz).
    resolution_m : (float, float, float)
        Cell sides (rx, ry, rz) in metres.

    Examples
    --------
    >>> w = Window((-80, -80, -30), (160, 160, 200), (0.05, 0.05, 0.01))
    >>> w.geom().tolist()
    [-80, -80, -30, 160, 160, 200]
    >>> w.n_cells
    5120000
    """

    origin_index: tuple[int, int, int]
    shape: tuple[int, int, int]
    resolution_m: tuple[float, float, float]

    @property
    def n_cells(self) -> int:
        """Return the number of cells of the window."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    def geom(self) -> npt.NDArray[np.int64]:
        """Return ``[ox, oy, oz, nx, ny, nz]`` as int64, the geometry argument of the kernels."""
        return np.array([*self.origin_index, *self.shape], dtype=np.int64)

    def res(self) -> npt.NDArray[np.float64]:
        """Return ``[rx, ry, rz]`` as float64 of shape (3,), the resolution argument."""
        return np.array(self.resolution_m, dtype=np.float64)

    def contains_index(self, gx: int, gy: int, gz: int) -> bool:
        """Return whether cell (gx, gy, gz) lies inside the window."""
        return all(o <= g < o + n for g, o, n in zip((gx, gy, gz), self.origin_index,
                                                      self.shape, strict=True))


class CellGrid(Protocol):
    """What Alg. 1 and the 2D rasters read of a 3D grid (a :class:`~.basemap.BaseMap` is one).

    Attributes
    ----------
    blocks : BlockStore
        The ring of cell records, in blocks (:class:`~aigtool.grid.blocks.BlockStore`).
    window : Window
        Its current geometry.
    occ_min : float
        Occupancy from which a cell counts as occupied (config ``grid.occ_min``).
    """

    @property
    def blocks(self) -> Any: ...  # pragma: no cover

    @property
    def window(self) -> Window: ...  # pragma: no cover

    @property
    def occ_min(self) -> float: ...  # pragma: no cover
