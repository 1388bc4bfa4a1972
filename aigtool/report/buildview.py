"""A finished build read back from its directory: the 2D map, the decisions, the summary.

The exports (``aigtool export``), the HTML report (``aigtool report``) and the Python API
(``aigtool.open_build``) read a build through :func:`read_build`: ``map.aig`` (through
:func:`aigtool.report.files.load_map`), ``summary.json``, ``decisions.csv`` and
``footholds.aig``. Nothing here writes.

The 2D map is the one ``elevation.png`` draws: the global map overlaid with the final base-map
window (:func:`aigtool.report.diff.map_raster`). Its ``occupancy`` is the highest occupancy of a
measured cell in each column of the final base-map window, NaN outside the window and in
columns no measurement reached (the global map keeps no occupancy).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.errors import AigtoolError

__all__ = ["MAP_AIG", "SUMMARY_JSON", "BuildReadError", "BuildView", "Map2D",
           "column_max_occupancy", "column_occupancy", "read_build", "require_build_dir"]

MAP_AIG = "map.aig"
SUMMARY_JSON = "summary.json"
DECISIONS_CSV = "decisions.csv"
FOOTHOLDS_AIG = "footholds.aig"


class BuildReadError(AigtoolError):
    """A directory is not a build, or a file of the build cannot be read."""


@dataclass(frozen=True)
class Map2D:
    """A 2D map on a cell box: the layers every export writes, and their geometry.

    Arrays have shape (nx, ny) and are indexed ``[ix, iy]``; cell ``[i, j]`` covers world x in
    ``[(gx0 + i) * res, (gx0 + i + 1) * res)`` and y likewise, in the world frame (``odom``).
    Elevation NaN = never seen (credibility 0 there).
    """

    elevation_m: npt.NDArray[np.float32]
    credibility: npt.NDArray[np.float32]
    occupancy: npt.NDArray[np.float32]
    gx0: int
    gy0: int
    resolution_m: float

    @property
    def shape(self) -> tuple[int, int]:
        """Return (nx, ny)."""
        return (int(self.elevation_m.shape[0]), int(self.elevation_m.shape[1]))

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Return world x, y (metres) of the minimum corner of cell ``[0, 0]``."""
        return (self.gx0 * self.resolution_m, self.gy0 * self.resolution_m)


@dataclass
class BuildView:
    """What a build directory holds, read back.

    Attributes
    ----------
    path : Path
        The build directory.
    summary : dict
        ``summary.json``.
    layers, meta : dict
        ``map.aig`` (:func:`aigtool.report.files.load_map`).
    elevation_m, credibility : ndarray, shape (nx, ny), float32
        The combined 2D map, indexed ``[ix, iy]``; NaN elevation (credibility 0) = never seen.
    t_ns : ndarray, shape (nx, ny), int64
        Time of each cell's data; int64 min where never seen.
    occupancy : ndarray, shape (nx, ny), float32
        See the module docstring.
    gx0, gy0 : int
        Cell index of element ``[0, 0]``; cell ``[i, j]`` covers world x in
        ``[(gx0 + i) * res, (gx0 + i + 1) * res)``, y likewise (frame ``odom``).
    resolution_m : float
        Cell side.
    cred_min : float
        The classification threshold the map was built with.
    decisions : list of dict
        ``decisions.csv`` rows (:func:`aigtool.report.decisions.read_decisions_csv`); empty
        when the build has none.
    foot_maps : dict or None
        ``footholds.aig`` layers (:func:`aigtool.report.decisions.load_foot_maps`), None when
        absent.
    foot_cell_m : float or None
        Foot-map cell side.
    """

    path: Path
    summary: dict[str, Any]
    layers: dict[str, np.ndarray]
    meta: dict[str, Any]
    elevation_m: npt.NDArray[np.float32]
    credibility: npt.NDArray[np.float32]
    t_ns: npt.NDArray[np.int64]
    occupancy: npt.NDArray[np.float32]
    gx0: int
    gy0: int
    resolution_m: float
    cred_min: float
    decisions: list[dict[str, Any]]
    foot_maps: dict[str, np.ndarray] | None
    foot_cell_m: float | None

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Return world x, y (metres) of the minimum corner of cell ``[0, 0]``."""
        return (self.gx0 * self.resolution_m, self.gy0 * self.resolution_m)

    @property
    def provenance(self) -> dict[str, str]:
        """Return the build's provenance (log, config and rules hashes, tool version)."""
        prov = self.meta.get("provenance") or self.summary.get("provenance") or {}
        return {str(k): str(v) for k, v in prov.items()}

    @property
    def world_frame(self) -> str:
        """Return the name of the build's world frame (``pose.world_frame``; "odom" for builds
        whose summary predates it)."""
        return str(self.summary.get("world_frame", "odom"))

    @property
    def log_path(self) -> Path:
        """Return the build's log as ``summary.json`` names it (it may no longer exist)."""
        return Path(self.summary["log"]["path"])

    def classified(self) -> npt.NDArray[np.bool_]:
        """Return the mask of classified cells: elevation known and credibility >= cred_min."""
        return np.isfinite(self.elevation_m) & (self.credibility >= self.cred_min)

    def map2d(self) -> Map2D:
        """Return the final 2D map (elevation, credibility, occupancy) with its geometry."""
        return Map2D(self.elevation_m, self.credibility, self.occupancy, self.gx0, self.gy0,
                     self.resolution_m)


def require_build_dir(path: str | os.PathLike[str]) -> Path:
    """Return `path` as a Path when it is a build directory (it holds ``summary.json``).

    Raises
    ------
    BuildReadError
        No such directory, or no ``summary.json`` and ``map.aig`` in it.
    """
    p = Path(path)
    if not p.exists():
        raise BuildReadError(f"{p}: no such build directory")
    if not p.is_dir():
        raise BuildReadError(f"{p}: not a build directory (a file; expected the output "
                             f"directory of `aigtool build`)")
    missing = [n for n in (SUMMARY_JSON, MAP_AIG) if not (p / n).is_file()]
    if missing:
        raise BuildReadError(f"{p}: not a build directory (no {' and no '.join(missing)})")
    return p


def _read_summary(path: Path) -> dict[str, Any]:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(obj.get("log", {}).get("path"), str):
            raise TypeError('no string "log"."path"')
    except (OSError, ValueError, AttributeError, TypeError) as exc:
        raise BuildReadError(f"{path}: expected the JSON summary of a build: {exc}") from None
    return dict(obj)


def column_max_occupancy(occ: npt.NDArray[Any], count: npt.NDArray[Any]
                         ) -> npt.NDArray[np.float32]:
    """Return the highest occupancy of a measured cell in each column (nx, ny), NaN if none.

    `occ` and `count` are (nx, ny, nz) arrays of one base map, in any z order (window order
    or the ring buffer's storage order give the same result).
    """
    measured = count > 0
    if occ.shape[2] == 0:
        return np.full(occ.shape[:2], np.nan, dtype=np.float32)
    col = np.where(measured, occ, -np.inf).max(axis=2)
    return np.where(measured.any(axis=2), col, np.nan).astype(np.float32)


def column_occupancy(columns: npt.NDArray[np.float32] | None, origin_xy: Any, gx0: int,
                     gy0: int, shape: tuple[int, int]) -> npt.NDArray[np.float32]:
    """Return the per-column occupancy (see the module docstring) on a raster box.

    Parameters
    ----------
    columns : ndarray, shape (wx, wy), or None
        :func:`column_max_occupancy` of the base map in window order; None when there is no
        base map.
    origin_xy : (int, int)
        Cell index of the window's column ``[0, 0]``.
    gx0, gy0, shape
        The raster's first cell index and its shape (nx, ny).

    Examples
    --------
    >>> occ = np.full((2, 1, 3), 0.5, np.float32); count = np.zeros((2, 1, 3), np.uint16)
    >>> occ[0, 0, 1], count[0, 0, 1] = 0.2, 4
    >>> cols = column_max_occupancy(occ, count)
    >>> column_occupancy(cols, (10, 0), 9, 0, (3, 1)).ravel().tolist()
    [nan, 0.20000000298023224, nan]
    """
    out = np.full(shape, np.nan, dtype=np.float32)
    if columns is None or origin_xy is None:
        return out
    ox, oy = int(origin_xy[0]), int(origin_xy[1])
    nx, ny = columns.shape
    x_lo, x_hi = max(gx0, ox), min(gx0 + shape[0], ox + nx)
    y_lo, y_hi = max(gy0, oy), min(gy0 + shape[1], oy + ny)
    if x_lo < x_hi and y_lo < y_hi:
        out[x_lo - gx0:x_hi - gx0, y_lo - gy0:y_hi - gy0] = \
            columns[x_lo - ox:x_hi - ox, y_lo - oy:y_hi - oy]
    return out


def _cred_min(meta: dict[str, Any]) -> float:
    try:
        return float(meta["base"]["grid"]["cred_min"])
    except (KeyError, TypeError, ValueError):
        from aigtool.config import GridConfig

        return float(GridConfig().cred_min)


def read_build(path: str | os.PathLike[str]) -> BuildView:
    """Return the build in directory `path` read back (see :class:`BuildView`).

    Raises
    ------
    BuildReadError
        `path` is not a build directory, or ``summary.json`` is not a build's summary.
    MapFileError
        ``map.aig`` or ``footholds.aig`` is corrupt.
    DecisionsError
        ``decisions.csv`` is malformed.
    """
    from aigtool.report.decisions import load_foot_maps, read_decisions_csv
    from aigtool.report.diff import map_raster
    from aigtool.report.files import load_map

    p = require_build_dir(path)
    summary = _read_summary(p / SUMMARY_JSON)
    layers, meta = load_map(p / MAP_AIG)
    raster = map_raster(layers, meta, source=str(p / MAP_AIG))
    shape = (int(raster.elevation_m.shape[0]), int(raster.elevation_m.shape[1]))
    base = meta.get("base")
    columns = origin = None
    if isinstance(base, dict) and "base/occ" in layers and "base/count" in layers:
        columns = column_max_occupancy(layers["base/occ"], layers["base/count"])
        origin = base["origin_index"]
    occupancy = column_occupancy(columns, origin, raster.gx0, raster.gy0, shape)
    decisions = read_decisions_csv(p / DECISIONS_CSV) if (p / DECISIONS_CSV).is_file() else []
    foot_maps: dict[str, np.ndarray] | None = None
    foot_cell_m: float | None = None
    if (p / FOOTHOLDS_AIG).is_file():
        foot_maps, foot_cell_m = load_foot_maps(p / FOOTHOLDS_AIG)
    return BuildView(p, summary, layers, meta, raster.elevation_m, raster.credibility,
                     raster.t_ns, occupancy, int(raster.gx0), int(raster.gy0),
                     float(raster.resolution_m), _cred_min(meta), decisions, foot_maps,
                     foot_cell_m)
