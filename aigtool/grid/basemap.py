"""The 3D base map: a ring of AIG cells in sparse blocks that scrolls with the robot (paper III-B).

The window covers the cell indices ``[ox, ox + nx) x [oy, oy + ny) x [oz, oz + nz)``; cell ``(gx,
gy, gz)`` lives in the storage slot ``(gx mod nx, gy mod ny, gz mod nz)``, so a scroll changes only
the origin and clears the slots whose cells left (grid_map's circular buffer, in 3D).

The slots are grouped into blocks of up to 16 x 16 x 8 cells, allocated the first time an update
writes into them (:class:`~aigtool.grid.blocks.BlockStore`, ``blocks``; docs/storage.md): the
memory grows with the cells observed, not with the window. A block holds the 15-byte
:data:`~aigtool.grid.cells.CELL_DTYPE` records of its cells, so a cell and its six neighbours
mostly lie within a few KB. The map holds data only: measurements come in through a
cell-update model (:mod:`aigtool.grid.model`, e.g. :class:`aigtool.grid.integrate.Integrator`)
that is handed ``blocks`` and :attr:`BaseMap.window`. ``cells``, ``occ``, ``cred``, ``count``,
``t_last_ns`` and ``sensor_mask`` are dense read-only copies in storage order (for inspection
and tests; they cost the window's volume); :meth:`BaseMap.edit` writes cells directly.

Scrolling (:meth:`BaseMap.move_to`): xy recentres on the robot's cell on every call; z follows
the body with hysteresis (see the method). Columns that leave are projected (Alg. 1, whole
height span) into the :class:`~aigtool.grid.globalmap.GlobalMap` before they are cleared.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import GridConfig
from aigtool.errors import MapFileError
from aigtool.grid.blocks import BlockStore
from aigtool.grid.cells import CELL_DTYPE, CELL_LAYERS, T_NEVER_NS, Window
from aigtool.grid.elevation import ColumnElevation, column_elevation
from aigtool.grid.globalmap import GlobalMap
from aigtool.grid.index import MAX_COORD_M, cell_index, storage_slices, window_origin_centered
from aigtool.grid.mapfile import LayerPieces

__all__ = ["BASE_LAYER_PREFIX", "CELL_DTYPE", "BaseMap", "Box", "MoveReport"]

BASE_LAYER_PREFIX = "base/"
"""Prefix of the base map's layer names in :meth:`BaseMap.to_layers`."""

_FORMAT = "aigtool.basemap"
_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Box:
    """A half-open box of cell indices ``[x0, x1) x [y0, y1) x [z0, z1)``."""

    x0: int
    x1: int
    y0: int
    y1: int
    z0: int
    z1: int

    @property
    def n_cells(self) -> int:
        """Return the number of cells in the box."""
        return max(0, self.x1 - self.x0) * max(0, self.y1 - self.y0) * max(0, self.z1 - self.z0)


@dataclass(frozen=True)
class MoveReport:
    """What one :meth:`BaseMap.move_to` did.

    Attributes
    ----------
    shift_cells : (int, int, int)
        Change of the window origin in cells (x, y, z).
    left : tuple of Box
        Disjoint boxes of the cells (old cell indices) that left the window and were cleared.
    columns_projected : int
        Columns whose defined elevation was written into the global map before clearing.
    """

    shift_cells: tuple[int, int, int]
    left: tuple[Box, ...]
    columns_projected: int

    @property
    def moved(self) -> bool:
        """Return whether the window moved at all."""
        return self.shift_cells != (0, 0, 0)


def _cells_of(length_m: float, resolution_m: float, what: str) -> int:
    n = round(length_m / resolution_m)
    if n < 1 or not math.isclose(n * resolution_m, length_m, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"{what} = {length_m} m is not a whole number of {resolution_m} m cells")
    return int(n)


class BaseMap:
    """The scrolling 3D advanced inference grid around the robot.

    Parameters
    ----------
    grid : GridConfig
        Geometry and thresholds (config ``[grid]``): resolutions, window size, height span,
        ``height_below_m``, ``z_scroll_step_m``, ``occ_min``, ``cred_min``.
    center_m : (float, float, float)
        Initial body position (world frame, metres) the window is placed around.
    global_map : GlobalMap, optional
        Where columns leaving the window are projected; by default a new one with the xy
        resolution and ``grid.global_tile_cells``.

    Examples
    --------
    >>> from aigtool.config import Config
    >>> bmap = BaseMap(Config().grid, center_m=(1.0, -2.0, 0.15))
    >>> bmap.window.shape, bmap.window.origin_index
    ((160, 160, 200), (-60, -120, -95))
    >>> bmap.cell(20, -40, 15)["occ"]
    0.5
    """

    def __init__(self, grid: GridConfig, *,
                 center_m: npt.ArrayLike = (0.0, 0.0, 0.0),
                 global_map: GlobalMap | None = None) -> None:
        rxy, rz = float(grid.resolution_xy_m), float(grid.resolution_z_m)
        if not (rxy > 0 and rz > 0):
            raise ValueError(f"resolutions must be > 0, got {rxy} and {rz}")
        nxy = _cells_of(grid.size_xy_m, rxy, "grid.size_xy_m")
        nz = _cells_of(grid.height_span_m, rz, "grid.height_span_m")
        self.grid = dataclasses.replace(grid)
        self.resolution_m: tuple[float, float, float] = (rxy, rxy, rz)
        self.shape: tuple[int, int, int] = (nxy, nxy, nz)
        self.occ_min = float(grid.occ_min)
        self.cred_min = float(grid.cred_min)
        self.z_step_cells = max(1, round(grid.z_scroll_step_m / rz))
        self.z_below_cells = round(grid.height_below_m / rz)
        if global_map is None:
            global_map = GlobalMap(rxy, grid.global_tile_cells)
        elif not math.isclose(global_map.resolution_m, rxy, rel_tol=1e-12):
            raise ValueError(f"global map resolution {global_map.resolution_m} m differs from "
                             f"the base map's {rxy} m")
        self.global_map = global_map
        self.blocks = BlockStore(self.shape)
        c = self._body_cell(center_m)
        self._z_anchor = self._nearest_anchor(c[2])
        self.origin_index: tuple[int, int, int] = (
            window_origin_centered(c[0], nxy), window_origin_centered(c[1], nxy),
            self._z_anchor - self.z_below_cells)

    # ------------------------------------------------------------ geometry

    @property
    def z_anchor_index(self) -> int:
        """Return the height cell index the z window is currently placed around."""
        return self._z_anchor

    @property
    def window(self) -> Window:
        """Return the window's current geometry (origin, shape, resolution)."""
        return Window(self.origin_index, self.shape, self.resolution_m)

    @property
    def n_cells(self) -> int:
        """Return the number of cells of the window."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    def cell_nbytes(self) -> int:
        """Return the resident bytes of the cells: the block table and the blocks in use.

        The pool's high-water mark counts (a freed block's memory is kept for the next one);
        the records, mark bytes and links of a block, docs/storage.md.
        """
        return self.blocks.nbytes()

    # ------------------------------------------------------------ dense access

    @property
    def cells(self) -> npt.NDArray[Any]:
        """Return a read-only dense copy of the records, (nx, ny, nz) in storage order."""
        out = self.blocks.dense()
        out.flags.writeable = False
        return out

    def _field(self, name: str) -> npt.NDArray[Any]:
        out = self.blocks.ring_field(name)
        out.flags.writeable = False
        return out

    occ = property(lambda self: self._field("occ"),
                   doc="Read-only dense copy of ``occ`` (float32), storage order.")
    cred = property(lambda self: self._field("cred"),
                    doc="Read-only dense copy of ``cred`` (float32), storage order.")
    count = property(lambda self: self._field("count"),
                     doc="Read-only dense copy of ``count`` (uint16), storage order.")
    t_last_ns = property(lambda self: self._field("t_last_ns"),
                         doc="Read-only dense copy of ``t_last_ns`` (int64), storage order.")
    sensor_mask = property(lambda self: self._field("sensor_mask"),
                           doc="Read-only dense copy of ``sensor_mask`` (uint8), storage order.")

    @contextmanager
    def edit(self) -> Iterator[npt.NDArray[Any]]:
        """Yield a writeable dense copy of the records (storage order), written back on exit.

        For tests and tools that set cells by hand (it costs the window's volume twice); blocks
        are allocated where a cell is no longer fresh and freed where all are fresh again.

        Examples
        --------
        >>> from aigtool.config import Config
        >>> bmap = BaseMap(Config().grid)
        >>> with bmap.edit() as cells:
        ...     cells["occ"][bmap.slot(0, 0, 0)] = 0.9
        >>> round(bmap.cell(0, 0, 0)["occ"], 3), bmap.blocks.blocks_in_use
        (0.9, 1)
        """
        dense = self.blocks.dense()
        yield dense
        self.blocks.load_dense(dense)

    def bounds_m(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """Return the window's extent ``((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi))`` in metres."""
        return tuple(  # type: ignore[return-value]
            (o * r, (o + n) * r) for o, n, r in zip(self.origin_index, self.shape,
                                                     self.resolution_m, strict=True))

    def contains_index(self, gx: int, gy: int, gz: int) -> bool:
        """Return whether cell (gx, gy, gz) lies inside the window."""
        return self.window.contains_index(gx, gy, gz)

    def slot(self, gx: int, gy: int, gz: int) -> tuple[int, int, int]:
        """Return the storage slot of cell (gx, gy, gz); raises IndexError outside the window."""
        if not self.contains_index(gx, gy, gz):
            raise IndexError(f"cell ({gx}, {gy}, {gz}) is outside the window starting at "
                             f"{self.origin_index} of shape {self.shape}")
        return (int(gx) % self.shape[0], int(gy) % self.shape[1], int(gz) % self.shape[2])

    def cell(self, gx: int, gy: int, gz: int) -> dict[str, Any]:
        """Return the contents of cell (gx, gy, gz) as a dict (for inspection and tests)."""
        rec = self.blocks.read(*self.slot(gx, gy, gz))
        return {name: rec[name].item() for name, _, _ in CELL_LAYERS}

    def _body_cell(self, position_m: npt.ArrayLike) -> tuple[int, int, int]:
        p = np.asarray(position_m, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all() or np.abs(p).max() > MAX_COORD_M:
            raise ValueError(f"position must be 3 finite coordinates within +-{MAX_COORD_M:g} m, "
                             f"got {position_m!r}")
        return (int(cell_index(p[0], self.resolution_m[0])),
                int(cell_index(p[1], self.resolution_m[1])),
                int(cell_index(p[2], self.resolution_m[2])))

    def _nearest_anchor(self, gz: int) -> int:
        s = self.z_step_cells
        return ((gz + s // 2) // s) * s

    # ------------------------------------------------------------ Alg. 1

    def elevation(self, gx0: int, gy0: int, bx: int, by: int, *, z_lo_m: float | None = None,
                  z_hi_m: float | None = None) -> ColumnElevation:
        """Return Alg. 1 over a block of columns (:func:`~.elevation.column_elevation`)."""
        return column_elevation(self, gx0, gy0, bx, by, z_lo_m=z_lo_m, z_hi_m=z_hi_m)

    # ------------------------------------------------------------ scrolling

    def planned_origin(self, position_m: npt.ArrayLike) -> tuple[int, int, int, int]:
        """Return the window origin (ox, oy, oz) and z anchor that :meth:`move_to` would set.

        Pure: nothing changes. A caller batching measurements uses it to tell whether a body
        position moves the window (and so must come between the batches before and after it).
        """
        c = self._body_cell(position_m)
        nx, ny, _ = self.shape
        anchor = self._z_anchor
        if abs(c[2] - anchor) >= self.z_step_cells:
            anchor = self._nearest_anchor(c[2])
        return (window_origin_centered(c[0], nx), window_origin_centered(c[1], ny),
                anchor - self.z_below_cells, anchor)

    def move_to(self, position_m: npt.ArrayLike) -> MoveReport:
        """Return what scrolled out after moving the window to the body position `position_m`.

        xy: the window is recentred so that the body's cell is at position ``n // 2`` (whole
        cells, on every call). z: the window keeps ``height_below_m`` below an anchor height
        that moves in whole steps of ``z_scroll_step_m``: once the body's height cell is a full
        step or more from the anchor, the anchor jumps to the multiple of the step nearest the
        body. The hysteresis keeps a body bobbing around a step boundary from scrolling (and
        projecting the whole window) on every call.

        Columns that leave in xy are projected into the global map (Alg. 1, whole height span),
        then cleared. For a z shift the whole window is projected first, then the layers that
        left are cleared.

        Parameters
        ----------
        position_m : (float, float, float)
            Body position, world frame ``odom``, metres.
        """
        nx, ny, nz = self.shape
        ox, oy, oz = self.origin_index
        new_ox, new_oy, new_oz, anchor = self.planned_origin(position_m)
        dx, dy, dz = new_ox - ox, new_oy - oy, new_oz - oz
        left: list[Box] = []
        projected = 0
        if dx or dy:
            # Old-window columns outside the new window: an x strip and a y strip (disjoint).
            kx0, kx1 = max(ox, new_ox), min(ox + nx, new_ox + nx)  # kept x range
            if kx0 >= kx1:
                strips = [(ox, ox + nx, oy, oy + ny)]
            else:
                strips = []
                if kx0 > ox:
                    strips.append((ox, kx0, oy, oy + ny))
                if kx1 < ox + nx:
                    strips.append((kx1, ox + nx, oy, oy + ny))
                ky0, ky1 = max(oy, new_oy), min(oy + ny, new_oy + ny)
                if ky0 >= ky1:
                    strips.append((kx0, kx1, oy, oy + ny))
                else:
                    if ky0 > oy:
                        strips.append((kx0, kx1, oy, ky0))
                    if ky1 < oy + ny:
                        strips.append((kx0, kx1, ky1, oy + ny))
            for x0, x1, y0, y1 in strips:
                projected += self._project(x0, y0, x1 - x0, y1 - y0)
                left.append(Box(x0, x1, y0, y1, oz, oz + nz))
            for x0, x1, y0, y1 in strips:
                for sx in storage_slices(x0, x1, nx):
                    for sy in storage_slices(y0, y1, ny):
                        self._clear((sx, sy))
            self.origin_index = (new_ox, new_oy, oz)
        if dz:
            projected += self._project(new_ox, new_oy, nx, ny)
            if abs(dz) >= nz:
                z0, z1 = oz, oz + nz
            elif dz > 0:
                z0, z1 = oz, oz + dz
            else:
                z0, z1 = oz + nz + dz, oz + nz
            # Old cells that left through z: those of the columns that stayed in xy.
            kx0, kx1 = max(ox, new_ox), min(ox + nx, new_ox + nx)
            ky0, ky1 = max(oy, new_oy), min(oy + ny, new_oy + ny)
            if kx0 < kx1 and ky0 < ky1:
                left.append(Box(kx0, kx1, ky0, ky1, z0, z1))
            for sz in storage_slices(z0, z1, nz):
                self._clear((slice(None), slice(None), sz))
            self.origin_index = (new_ox, new_oy, new_oz)
            self._z_anchor = anchor
        return MoveReport((dx, dy, dz), tuple(left), projected)

    def _project(self, gx0: int, gy0: int, bx: int, by: int,
                 target: GlobalMap | None = None) -> int:
        """Project columns of the window (Alg. 1, whole span) into the global map (or `target`)."""
        col = column_elevation(self, gx0, gy0, bx, by)
        into = self.global_map if target is None else target
        return into.merge(gx0, gy0, col.elevation_m, col.credibility, col.t_ns)

    def _clear(self, where: Any) -> None:
        """Reset the slots ``where`` (2 or 3 plain slices) to fresh; blocks left fresh are freed."""
        sx, sy, sz = (*where, slice(None))[:3]
        self.blocks.clear(sx, sy, sz)

    def project_all(self) -> int:
        """Return the number of columns written by projecting the whole window into the global map.

        The base map is unchanged. Use it before saving or ending a run, so the global map holds
        the window's latest surface too.
        """
        ox, oy, _ = self.origin_index
        return self._project(ox, oy, self.shape[0], self.shape[1])

    def global_with_window(self) -> GlobalMap:
        """Return a copy of the global map with the whole window projected into it.

        What ``map.aig``'s global layers hold at the end of a build or a live snapshot: the
        columns that scrolled out and the window's surface as it is now (docs/storage.md,
        "The global map at the end of a build"). The map itself, and so everything the
        pipeline does after, is unchanged.
        """
        into = self.global_map.copy()
        ox, oy, _ = self.origin_index
        self._project(ox, oy, self.shape[0], self.shape[1], into)
        return into

    # ------------------------------------------------------------ map file

    def window_array(self, name: str) -> npt.NDArray[Any]:
        """Return a copy of cell layer `name` in window order.

        Element ``[i, j, k]`` is cell ``(ox + i, oy + j, oz + k)``: the ring buffer unrolled, so
        the result does not depend on the scroll history.
        """
        if name not in {n for n, _, _ in CELL_LAYERS}:
            raise KeyError(f"no cell layer '{name}' (expected one of "
                           f"{', '.join(n for n, _, _ in CELL_LAYERS)})")
        return self.blocks.ring_field(name, self.origin_index)

    def layer_views(self) -> Mapping[str, LayerPieces]:
        """Return the layers of :meth:`to_layers` as a mapping of layers unrolled when written.

        Each value is a :class:`~aigtool.grid.mapfile.LayerPieces` that unrolls its layer a few
        x planes at a time (about :data:`_PIECE_BYTES`), so that ``encode_map`` holds a few MiB
        of it instead of a window-order copy of up to 8 bytes per window cell (the peak of a
        build with a large window; docs/storage.md); ``np.asarray`` gives the whole array.
        Write it before the map changes again.
        """
        return _WindowLayers(self)

    def window_planes(self, name: str, i0: int, i1: int) -> npt.NDArray[Any]:
        """Return the planes ``i0 <= i < i1`` of :meth:`window_array` (name checked there)."""
        return self.blocks.ring_field(name, self.origin_index, (i0, i1))

    def to_layers(self) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
        """Return the base map as named layers and a JSON-able meta dict (for ``encode_map``).

        Layers ``base/occ`` float32, ``base/cred`` float32, ``base/count`` uint16,
        ``base/t_last_ns`` int64 and ``base/sensor_mask`` uint8, each (nx, ny, nz) in window
        order (see :meth:`window_array`). Meta ``{"base": {...}}``: format, origin index, shape,
        resolutions, z anchor and the grid config. The global map is saved separately
        (:meth:`GlobalMap.to_layers`); the two dicts can be merged, their names do not collide.
        """
        layers = {BASE_LAYER_PREFIX + name: self.window_array(name) for name, _, _ in CELL_LAYERS}
        return layers, self.layers_meta()

    def layers_meta(self) -> dict[str, Any]:
        """Return the meta dict ``{"base": {...}}`` of :meth:`to_layers`."""
        return {"base": {
            "format": _FORMAT, "version": _FORMAT_VERSION,
            "origin_index": list(self.origin_index), "shape": list(self.shape),
            "resolution_m": list(self.resolution_m), "z_anchor_index": self._z_anchor,
            "grid": dataclasses.asdict(self.grid), "t_never_ns": int(T_NEVER_NS),
            "layout": "window order: element [i, j, k] is cell (ox+i, oy+j, oz+k); "
                      "cell k covers z in [(oz+k)*rz, (oz+k+1)*rz)"}}

    @classmethod
    def from_layers(cls, layers: Mapping[str, npt.NDArray[Any]], meta: Mapping[str, Any], *,
                    global_map: GlobalMap | None = None,
                    source: str = "map layers") -> BaseMap:
        """Return the BaseMap that :meth:`to_layers` produced these layers and meta from.

        Parameters
        ----------
        layers, meta
            As returned by :meth:`to_layers` (possibly merged with other maps' layers).
        global_map
            As for the constructor.
        source : str
            Name of the file or place the layers came from, for error messages.

        Raises
        ------
        MapFileError
            When a layer or meta key is missing or inconsistent.
        """
        m = meta.get("base")
        if not isinstance(m, Mapping) or m.get("format") != _FORMAT:
            raise MapFileError(f"{source}: expected meta 'base' of format '{_FORMAT}', found "
                               f"{None if not isinstance(m, Mapping) else m.get('format')!r}")
        if m.get("version") != _FORMAT_VERSION:
            raise MapFileError(f"{source}: base map version {m.get('version')!r} is not "
                               f"{_FORMAT_VERSION}")
        try:
            grid = GridConfig(**m["grid"])
            origin = tuple(int(v) for v in m["origin_index"])
            shape = tuple(int(v) for v in m["shape"])
            anchor = int(m["z_anchor_index"])
            bmap = cls(grid, global_map=global_map)
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFileError(f"{source}: bad base map geometry in meta: {exc}") from None
        if shape != bmap.shape or len(origin) != 3:
            raise MapFileError(f"{source}: base map shape {shape} does not match its grid "
                               f"config (expected {bmap.shape})")
        bmap.origin_index = (origin[0], origin[1], origin[2])
        bmap._z_anchor = anchor
        for name, dtype, _ in CELL_LAYERS:
            key = BASE_LAYER_PREFIX + name
            if key not in layers:
                raise MapFileError(f"{source}: layer '{key}' missing")
            arr = layers[key]
            if arr.dtype != np.dtype(dtype) or arr.shape != shape:
                raise MapFileError(f"{source}: layer '{key}' expected {np.dtype(dtype)} of shape "
                                   f"{shape}, found {arr.dtype} of shape {arr.shape}")
            bmap.blocks.load_field(name, arr, bmap.origin_index)
        return bmap


_PIECE_BYTES = 4 * 2**20
"""Bytes of a piece of a layer of :meth:`BaseMap.layer_views` (whole x planes, at least one)."""


class _WindowLayers(Mapping[str, Any]):
    """The base map's cell layers in window order, each unrolled piece by piece when written."""

    def __init__(self, bmap: BaseMap) -> None:
        self._bmap = bmap
        self._names = {BASE_LAYER_PREFIX + name: name for name, _, _ in CELL_LAYERS}

    def __getitem__(self, key: str) -> LayerPieces:
        name = self._names[key]
        bmap = self._bmap
        dtype = {n: np.dtype(d) for n, d, _ in CELL_LAYERS}[name]
        nx, ny, nz = bmap.shape
        step = max(1, _PIECE_BYTES // (ny * nz * dtype.itemsize))

        def pieces() -> Iterator[npt.NDArray[Any]]:
            for i0 in range(0, nx, step):
                yield bmap.window_planes(name, i0, min(nx, i0 + step))

        return LayerPieces(dtype, bmap.shape, pieces)

    def __iter__(self) -> Any:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)
