"""The unbounded, tiled 2D global map: elevation, credibility and time of the last update.

Columns of the base map are projected into it (Alg. 1 over the whole height span) when they leave
the scrolling window, and the whole window when the height window moves. The map is a dict of
square tiles of ``tile_cells`` x ``tile_cells`` cells keyed by tile index ``(tx, ty) =
(floor(gx / tile_cells), floor(gy / tile_cells))``; a tile exists once a defined value was
written into it. Every iteration runs over tiles in sorted key order, so output never depends on
insertion order.

Merge rule: a defined new elevation replaces the old value of the cell (with its credibility and
time), whatever the times; an undefined one (NaN) never erases a defined one. The map therefore
keeps the last surface seen in every column even after the base map forgot it.

Arrays are indexed ``[x, y]`` (x first, like the base map), not in image row order.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.errors import MapFileError
from aigtool.grid.cells import T_NEVER_NS, CellGrid
from aigtool.grid.elevation import column_elevation

__all__ = ["GLOBAL_LAYER_PREFIX", "GlobalMap", "Raster", "combined_raster"]

GLOBAL_LAYER_PREFIX = "global/"
"""Prefix of the global map's layer names in :meth:`GlobalMap.to_layers`."""

_FORMAT = "aigtool.globalmap"
_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Raster:
    """A dense 2D window of a global map (or of global map + base map).

    Attributes
    ----------
    elevation_m : ndarray, shape (bx, by), float32
        Surface height, world z in metres; NaN = unknown.
    credibility : ndarray, shape (bx, by), float32
        Credibility in [0, 1]; 0 where unknown.
    t_ns : ndarray, shape (bx, by), int64
        Time of the data (int64 ns); ``T_NEVER_NS`` where unknown.
    gx0, gy0 : int
        Cell index of element [0, 0]; element [i, j] is cell (gx0 + i, gy0 + j).
    resolution_m : float
        Cell side in metres.
    """

    elevation_m: npt.NDArray[np.float32]
    credibility: npt.NDArray[np.float32]
    t_ns: npt.NDArray[np.int64]
    gx0: int
    gy0: int
    resolution_m: float


@dataclass
class _Tile:
    elevation_m: npt.NDArray[np.float32]
    credibility: npt.NDArray[np.float32]
    t_ns: npt.NDArray[np.int64]


def _check_int(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(v).__name__}")
    return int(v)


class GlobalMap:
    """An unbounded tiled 2D map of elevation, credibility and update time.

    Parameters
    ----------
    resolution_m : float
        Cell side in metres (the base map's xy resolution), > 0.
    tile_cells : int
        Side of a tile in cells (config ``grid.global_tile_cells``), >= 1.
    """

    def __init__(self, resolution_m: float, tile_cells: int = 64) -> None:
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise ValueError(f"resolution_m must be > 0, got {resolution_m!r}")
        tc = _check_int("tile_cells", tile_cells)
        if tc < 1:
            raise ValueError(f"tile_cells must be >= 1, got {tile_cells}")
        self.resolution_m = float(resolution_m)
        self.tile_cells = tc
        self._tiles: dict[tuple[int, int], _Tile] = {}

    def copy(self) -> GlobalMap:
        """Return an independent copy of the map (its tiles copied)."""
        out = GlobalMap(self.resolution_m, self.tile_cells)
        out._tiles = {k: _Tile(t.elevation_m.copy(), t.credibility.copy(), t.t_ns.copy())
                      for k, t in self._tiles.items()}
        return out

    # ------------------------------------------------------------ queries

    @property
    def n_tiles(self) -> int:
        """Return the number of allocated tiles."""
        return len(self._tiles)

    def tiles(self) -> Iterator[tuple[tuple[int, int], npt.NDArray[np.float32],
                                      npt.NDArray[np.float32], npt.NDArray[np.int64]]]:
        """Yield ``((tx, ty), elevation_m, credibility, t_ns)`` per tile in sorted key order.

        The arrays (``(tile_cells, tile_cells)``, indexed [x, y]) are the map's own; do not
        modify them.
        """
        for key in sorted(self._tiles):
            t = self._tiles[key]
            yield key, t.elevation_m, t.credibility, t.t_ns

    def defined_bounds(self) -> tuple[int, int, int, int] | None:
        """Return ``(gx0, gy0, gx1, gy1)``, the half-open cell box of all defined cells, or None."""
        box: list[int] | None = None
        tc = self.tile_cells
        for (tx, ty), elev, _, _ in self.tiles():
            defined = np.isfinite(elev)
            if not defined.any():
                continue
            xs = np.flatnonzero(defined.any(axis=1))
            ys = np.flatnonzero(defined.any(axis=0))
            b = [tx * tc + int(xs[0]), ty * tc + int(ys[0]),
                 tx * tc + int(xs[-1]) + 1, ty * tc + int(ys[-1]) + 1]
            if box is None:
                box = b
            else:
                box = [min(box[0], b[0]), min(box[1], b[1]), max(box[2], b[2]),
                       max(box[3], b[3])]
        return None if box is None else (box[0], box[1], box[2], box[3])

    def raster(self, gx0: int, gy0: int, bx: int, by: int) -> Raster:
        """Return a dense copy of the cells ``[gx0, gx0 + bx) x [gy0, gy0 + by)``.

        Cells of missing tiles come back unknown (NaN, 0, ``T_NEVER_NS``).
        """
        gx0, gy0 = _check_int("gx0", gx0), _check_int("gy0", gy0)
        bx, by = _check_int("bx", bx), _check_int("by", by)
        if bx < 0 or by < 0:
            raise ValueError(f"raster size must be >= 0, got ({bx}, {by})")
        elev = np.full((bx, by), np.nan, dtype=np.float32)
        cred = np.zeros((bx, by), dtype=np.float32)
        t = np.full((bx, by), T_NEVER_NS, dtype=np.int64)
        for (tx, ty), sx, sy, dx, dy in self._overlaps(gx0, gy0, bx, by):
            tile = self._tiles.get((tx, ty))
            if tile is None:
                continue
            elev[dx, dy] = tile.elevation_m[sx, sy]
            cred[dx, dy] = tile.credibility[sx, sy]
            t[dx, dy] = tile.t_ns[sx, sy]
        return Raster(elev, cred, t, gx0, gy0, self.resolution_m)

    # ------------------------------------------------------------ updates

    def merge(self, gx0: int, gy0: int, elevation_m: npt.ArrayLike, credibility: npt.ArrayLike,
              t_ns: npt.ArrayLike) -> int:
        """Return the number of cells written by merging a block of columns into the map.

        Parameters
        ----------
        gx0, gy0 : int
            Cell index of element [0, 0] of the block.
        elevation_m : array_like, shape (bx, by), float
            New elevations (world z, metres); NaN = undefined, which never erases a value.
        credibility : array_like, shape (bx, by), float
            Credibility in [0, 1] of each new elevation.
        t_ns : array_like of int64, shape (bx, by) or scalar
            Time of each new value.
        """
        gx0, gy0 = _check_int("gx0", gx0), _check_int("gy0", gy0)
        elev = np.asarray(elevation_m, dtype=np.float64)
        if elev.ndim != 2:
            raise ValueError(f"elevation_m must be 2D (bx, by), got shape {elev.shape}")
        cred = np.asarray(credibility, dtype=np.float64)
        if cred.shape != elev.shape:
            raise ValueError(f"credibility must have shape {elev.shape}, got {cred.shape}")
        t = np.broadcast_to(np.asarray(t_ns, dtype=np.int64), elev.shape)
        defined = np.isfinite(elev)
        if not defined.any():
            return 0
        written = 0
        bx, by = elev.shape
        tc = self.tile_cells
        for key, sx, sy, dx, dy in self._overlaps(gx0, gy0, bx, by):
            sel = defined[dx, dy]
            if not sel.any():
                continue
            tile = self._tiles.get(key)
            if tile is None:
                tile = _Tile(np.full((tc, tc), np.nan, dtype=np.float32),
                             np.zeros((tc, tc), dtype=np.float32),
                             np.full((tc, tc), T_NEVER_NS, dtype=np.int64))
                self._tiles[key] = tile
            # Basic slices are views: the masked writes land in the tile itself.
            tile.elevation_m[sx, sy][sel] = elev[dx, dy][sel]
            tile.credibility[sx, sy][sel] = cred[dx, dy][sel]
            tile.t_ns[sx, sy][sel] = t[dx, dy][sel]
            written += int(sel.sum())
        return written

    def _overlaps(self, gx0: int, gy0: int, bx: int, by: int
                  ) -> Iterator[tuple[tuple[int, int], slice, slice, slice, slice]]:
        """Yield (tile key, tile x slice, tile y slice, block x slice, block y slice), sorted."""
        if bx == 0 or by == 0:
            return
        tc = self.tile_cells
        for tx in range(gx0 // tc, (gx0 + bx - 1) // tc + 1):
            x_lo, x_hi = max(gx0, tx * tc), min(gx0 + bx, (tx + 1) * tc)
            for ty in range(gy0 // tc, (gy0 + by - 1) // tc + 1):
                y_lo, y_hi = max(gy0, ty * tc), min(gy0 + by, (ty + 1) * tc)
                yield ((tx, ty), slice(x_lo - tx * tc, x_hi - tx * tc),
                       slice(y_lo - ty * tc, y_hi - ty * tc),
                       slice(x_lo - gx0, x_hi - gx0), slice(y_lo - gy0, y_hi - gy0))

    # ------------------------------------------------------------ map file

    def to_layers(self) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
        """Return the map as named layers and a JSON-able meta dict (for ``mapfile.encode_map``).

        Layers (K = number of tiles, T = tile_cells; tiles in sorted key order):
        ``global/tile_index`` int64 (K, 2) of (tx, ty); ``global/elevation_m`` float32 (K, T, T);
        ``global/credibility`` float32 (K, T, T); ``global/t_ns`` int64 (K, T, T). Each tile is
        indexed [x, y] from its lower corner (tx * T, ty * T). Meta: ``{"global": {...}}``.
        """
        keys = sorted(self._tiles)
        tc = self.tile_cells
        k = len(keys)
        idx = np.array(keys, dtype=np.int64).reshape(k, 2)
        elev = np.empty((k, tc, tc), dtype=np.float32)
        cred = np.empty((k, tc, tc), dtype=np.float32)
        t = np.empty((k, tc, tc), dtype=np.int64)
        for i, key in enumerate(keys):
            tile = self._tiles[key]
            elev[i], cred[i], t[i] = tile.elevation_m, tile.credibility, tile.t_ns
        p = GLOBAL_LAYER_PREFIX
        layers: dict[str, npt.NDArray[Any]] = {
            f"{p}tile_index": idx, f"{p}elevation_m": elev, f"{p}credibility": cred,
            f"{p}t_ns": t}
        meta: dict[str, Any] = {"global": {"format": _FORMAT, "version": _FORMAT_VERSION,
                           "resolution_m": self.resolution_m, "tile_cells": tc,
                           "n_tiles": k, "t_never_ns": int(T_NEVER_NS),
                           "layout": "tile k covers cells [tx*T, tx*T+T) x [ty*T, ty*T+T), "
                                     "indexed [x, y]; tiles sorted by (tx, ty)"}}
        return layers, meta

    @classmethod
    def from_layers(cls, layers: Mapping[str, npt.NDArray[Any]], meta: Mapping[str, Any], *,
                    source: str = "map layers") -> GlobalMap:
        """Return the GlobalMap that :meth:`to_layers` produced these layers and meta from.

        Raises
        ------
        MapFileError
            When a layer or meta key is missing or inconsistent; the message names `source`.
        """
        m = meta.get("global")
        if not isinstance(m, Mapping) or m.get("format") != _FORMAT:
            raise MapFileError(f"{source}: expected meta 'global' of format '{_FORMAT}', "
                               f"found {type(m).__name__ if m is None else m.get('format')!r}")
        if m.get("version") != _FORMAT_VERSION:
            raise MapFileError(f"{source}: global map version {m.get('version')!r} is not "
                               f"{_FORMAT_VERSION}")
        try:
            gmap = cls(float(m["resolution_m"]), int(m["tile_cells"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFileError(f"{source}: bad global map geometry in meta: {exc}") from None
        tc = gmap.tile_cells
        p = GLOBAL_LAYER_PREFIX
        want: dict[str, tuple[np.dtype[Any], int]] = {
            f"{p}tile_index": (np.dtype(np.int64), 2), f"{p}elevation_m": (np.dtype(np.float32), 3),
            f"{p}credibility": (np.dtype(np.float32), 3), f"{p}t_ns": (np.dtype(np.int64), 3)}
        for name, (dtype, ndim) in want.items():
            if name not in layers:
                raise MapFileError(f"{source}: layer '{name}' missing")
            arr = layers[name]
            if arr.dtype != dtype or arr.ndim != ndim:
                raise MapFileError(f"{source}: layer '{name}' expected {dtype} with {ndim} axes, "
                                   f"found {arr.dtype} with shape {arr.shape}")
        idx = layers[f"{p}tile_index"]
        k = idx.shape[0]
        if idx.shape != (k, 2):
            raise MapFileError(f"{source}: layer '{p}tile_index' expected shape (K, 2), "
                               f"found {idx.shape}")
        for name in ("elevation_m", "credibility", "t_ns"):
            if layers[p + name].shape != (k, tc, tc):
                raise MapFileError(f"{source}: layer '{p}{name}' expected shape {(k, tc, tc)}, "
                                   f"found {layers[p + name].shape}")
        keys = [(int(a), int(b)) for a, b in idx]
        if keys != sorted(set(keys)):
            raise MapFileError(f"{source}: layer '{p}tile_index' is not sorted and unique")
        for i, key in enumerate(keys):
            gmap._tiles[key] = _Tile(np.array(layers[f"{p}elevation_m"][i], dtype=np.float32),
                                     np.array(layers[f"{p}credibility"][i], dtype=np.float32),
                                     np.array(layers[f"{p}t_ns"][i], dtype=np.int64))
        return gmap


def default_box(global_map: GlobalMap, base_map: CellGrid | None = None
                ) -> tuple[int, int, int, int] | None:
    """Return the half-open cell box (gx0, gy0, gx1, gy1) of the global map's defined cells and
    the base map's window, or None when there is neither."""
    boxes = []
    gb = global_map.defined_bounds()
    if gb is not None:
        boxes.append(gb)
    if base_map is not None:
        ox, oy, _ = base_map.window.origin_index
        nx, ny, _ = base_map.window.shape
        boxes.append((ox, oy, ox + nx, oy + ny))
    if not boxes:
        return None
    return (min(b[0] for b in boxes), min(b[1] for b in boxes),
            max(b[2] for b in boxes), max(b[3] for b in boxes))


def combined_raster(global_map: GlobalMap, base_map: CellGrid | None = None, *,
                    box: tuple[int, int, int, int] | None = None) -> Raster:
    """Return the 2D raster of the global map overlaid with the base map's window (Alg. 1).

    Neither map is modified. Inside the window, a column's base-map elevation (whole height span)
    is used where it is defined and at least as new as the global map's value there (freshest
    data wins); an undefined base-map column never hides a defined global value.

    Parameters
    ----------
    global_map : GlobalMap
        The global map.
    base_map : CellGrid, optional
        The current base map (:class:`~aigtool.grid.basemap.BaseMap`); its xy resolution must
        equal the global map's.
    box : (gx0, gy0, gx1, gy1), optional
        Half-open cell box to rasterise. Default: the bounding box of the global map's defined
        cells and the base map's window.

    Returns
    -------
    Raster
        Of shape (gx1 - gx0, gy1 - gy0); empty (0, 0) when there is nothing to show.

    Examples
    --------
    >>> g = GlobalMap(0.05, tile_cells=4)
    >>> g.merge(0, 0, [[0.1, 0.2]], [[0.9, 0.5]], 100)
    2
    >>> r = combined_raster(g)
    >>> r.elevation_m.astype(float).round(3).tolist(), (r.gx0, r.gy0)
    ([[0.1, 0.2]], (0, 0))
    """
    window = None if base_map is None else base_map.window
    if window is not None and not math.isclose(window.resolution_m[0], global_map.resolution_m,
                                               rel_tol=1e-12):
        raise ValueError(f"base map resolution {window.resolution_m[0]} m differs from the "
                         f"global map's {global_map.resolution_m} m")
    if box is None:
        box = default_box(global_map, base_map) or (0, 0, 0, 0)
    gx0, gy0, gx1, gy1 = (_check_int("box", v) for v in box)
    if gx1 < gx0 or gy1 < gy0:
        raise ValueError(f"box must have gx1 >= gx0 and gy1 >= gy0, got {box}")
    out = global_map.raster(gx0, gy0, gx1 - gx0, gy1 - gy0)
    if base_map is None or window is None:
        return out
    ox, oy, _ = window.origin_index
    nx, ny, _ = window.shape
    x_lo, x_hi = max(gx0, ox), min(gx1, ox + nx)
    y_lo, y_hi = max(gy0, oy), min(gy1, oy + ny)
    if x_lo >= x_hi or y_lo >= y_hi:
        return out
    col = column_elevation(base_map, x_lo, y_lo, x_hi - x_lo, y_hi - y_lo)
    dx, dy = slice(x_lo - gx0, x_hi - gx0), slice(y_lo - gy0, y_hi - gy0)
    g_elev, g_t = out.elevation_m[dx, dy], out.t_ns[dx, dy]
    use = np.isfinite(col.elevation_m) & (~np.isfinite(g_elev) | (col.t_ns >= g_t))
    out.elevation_m[dx, dy] = np.where(use, col.elevation_m.astype(np.float32), g_elev)
    out.credibility[dx, dy] = np.where(use, col.credibility.astype(np.float32),
                                       out.credibility[dx, dy])
    out.t_ns[dx, dy] = np.where(use, col.t_ns, g_t)
    return out
