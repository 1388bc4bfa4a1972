"""The inputs of `aigtool diff`: a map file or a build directory, checked and turned into maps."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aigtool.errors import MapFileError
from aigtool.grid.basemap import BaseMap
from aigtool.grid.globalmap import GlobalMap, Raster, combined_raster
from aigtool.report.builddir import MAP_AIG, BuildDir
from aigtool.report.diff.results import BASE_FIELDS
from aigtool.report.files import load_map

__all__ = ["Window", "base_window", "load_diff_input", "map_raster", "maps_of",
           "resolve_map_path"]


def resolve_map_path(path: str | os.PathLike[str]) -> Path:
    """Return the map file for `path`: the file itself, or ``map.aig`` inside a build directory.

    Raises
    ------
    MapFileError
        `path` does not exist, or is a directory without ``map.aig``.
    """
    p = Path(path)
    if p.is_dir():
        f = BuildDir(p).map_path
        if not f.is_file():
            raise MapFileError(f"{p}: no {MAP_AIG} in this directory (expected an .aig "
                               f"file or a build directory of `aigtool build`)")
        return f
    if not p.exists():
        raise MapFileError(f"{p}: no such map file or build directory")
    return p


def load_diff_input(path: str | os.PathLike[str]
                    ) -> tuple[dict[str, np.ndarray], dict[str, Any], str]:
    """Return ``(layers, meta, name)`` of the map at `path` (an .aig file or a build directory).

    Raises
    ------
    MapFileError
        Missing, unreadable, corrupt or truncated file, or a directory without ``map.aig``.
    """
    f = resolve_map_path(path)
    layers, meta = load_map(f)
    if not any(name.startswith("global/") for name in layers):
        raise MapFileError(f"{f}: not a map of `aigtool build`: no global/ layers (found "
                           f"{', '.join(sorted(layers)) or 'no layers'})")
    return layers, meta, str(f)


@dataclass(frozen=True)
class Window:
    """The geometry of a map file's base-map window: origin cell, shape, cell size, occ_min."""

    origin: tuple[int, int, int]
    shape: tuple[int, int, int]
    resolution_m: tuple[float, float, float]
    occ_min: float


def base_window(layers: Mapping[str, np.ndarray], meta: Mapping[str, Any],
                source: str) -> Window | None:
    """Return the base map's geometry, None when the map has no base map; check the layers."""
    if not any(name.startswith("base/") for name in layers):
        return None
    m = meta.get("base")
    try:
        assert isinstance(m, Mapping)
        origin = tuple(int(v) for v in m["origin_index"])
        shape = tuple(int(v) for v in m["shape"])
        res = tuple(float(v) for v in m["resolution_m"])
        occ_min = float(m["grid"]["occ_min"])
        if len(origin) != 3 or len(shape) != 3 or len(res) != 3:
            raise ValueError("expected 3 values each")
    except (AssertionError, KeyError, TypeError, ValueError) as exc:
        raise MapFileError(f"{source}: bad base map geometry in meta 'base': "
                           f"{type(exc).__name__} {exc}") from None
    for name, _ in BASE_FIELDS:
        key = "base/" + name
        if key not in layers:
            raise MapFileError(f"{source}: layer '{key}' missing")
        if layers[key].shape != shape:
            raise MapFileError(f"{source}: layer '{key}' expected shape {shape}, found "
                               f"{layers[key].shape}")
    return Window(origin, shape, res, occ_min)  # type: ignore[arg-type]


def maps_of(layers: Mapping[str, np.ndarray], meta: Mapping[str, Any],
            source: str) -> tuple[GlobalMap, BaseMap | None]:
    """Return the global map and (when the file has one) the base map of a map file."""
    gmap = GlobalMap.from_layers(layers, meta, source=source)
    if base_window(layers, meta, source) is None:
        return gmap, None
    try:
        return gmap, BaseMap.from_layers(layers, meta, global_map=gmap, source=source)
    except ValueError as exc:  # geometry the BaseMap refuses (e.g. resolutions that differ)
        raise MapFileError(f"{source}: inconsistent base map: {exc}") from None


def map_raster(layers: Mapping[str, np.ndarray], meta: Mapping[str, Any], *,
               box: tuple[int, int, int, int] | None = None,
               source: str = "map layers") -> Raster:
    """Return the combined 2D raster of a map file's layers (global map + base-map window).

    :func:`aigtool.grid.globalmap.combined_raster` of the file's maps: inside the window a
    column's Alg. 1 elevation (whole span) replaces the global value where it is defined and at
    least as new.

    Parameters
    ----------
    layers, meta
        As returned by :func:`aigtool.report.files.load_map` for a map of ``aigtool build``.
    box : (gx0, gy0, gx1, gy1), optional
        Half-open cell box; default the bounding box of the defined global cells and the window.
    source : str
        Name of the file, for error messages.

    Raises
    ------
    MapFileError
        Missing or inconsistent layers or meta.
    """
    gmap, bmap = maps_of(layers, meta, source)
    return combined_raster(gmap, bmap, box=box)
