"""``aigtool.open_build(path)``: a build's maps as named arrays, its decisions as a DataFrame.

The reading half of the Python API (:mod:`aigtool.api`, docs/python-api.md): the 2D maps as
numpy arrays with their geometry, every layer and the meta of ``map.aig``, the foothold
decisions as a pandas DataFrame and the summary as a dict.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["Build", "MapGeometry", "open_build"]


@dataclass(frozen=True)
class MapGeometry:
    """Where the cells of the 2D maps are.

    Attributes
    ----------
    resolution_m : float
        Cell side, metres.
    gx0, gy0 : int
        Cell index of element ``[0, 0]``; element ``[i, j]`` covers world x in
        ``[(gx0 + i) * res, (gx0 + i + 1) * res)`` and y likewise.
    shape : (int, int)
        (nx, ny): arrays are indexed ``[ix, iy]``, x first.
    frame : str
        The world frame (z up), ``odom``.
    """

    resolution_m: float
    gx0: int
    gy0: int
    shape: tuple[int, int]
    frame: str = "odom"

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Return world x, y (metres) of the minimum corner of cell ``[0, 0]``."""
        return (self.gx0 * self.resolution_m, self.gy0 * self.resolution_m)

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """Return (x_min, x_max, y_min, y_max) in metres: ``imshow(a.T, extent=...)`` ready."""
        x0, y0 = self.origin_xy_m
        return (x0, x0 + self.shape[0] * self.resolution_m, y0,
                y0 + self.shape[1] * self.resolution_m)

    def x_m(self) -> np.ndarray:
        """Return the x of each column of cells' centre (nx,), metres."""
        return (self.gx0 + np.arange(self.shape[0]) + 0.5) * self.resolution_m

    def y_m(self) -> np.ndarray:
        """Return the y of each row of cells' centre (ny,), metres."""
        return (self.gy0 + np.arange(self.shape[1]) + 0.5) * self.resolution_m

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int] | None:
        """Return the array index ``(ix, iy)`` of the cell holding world (x, y), or None.

        Examples
        --------
        >>> g = MapGeometry(0.05, -8, -80, (219, 160))
        >>> g.cell_of(0.0, 0.0), g.cell_of(100.0, 0.0)
        ((8, 80), None)
        """
        ix = int(np.floor(x_m / self.resolution_m)) - self.gx0
        iy = int(np.floor(y_m / self.resolution_m)) - self.gy0
        if 0 <= ix < self.shape[0] and 0 <= iy < self.shape[1]:
            return ix, iy
        return None


@dataclass
class Build:
    """A build directory read back (:func:`open_build`).

    Attributes
    ----------
    path : Path
        The build directory.
    maps : dict of str to ndarray
        The 2D map (the one ``elevation.png`` draws), each (nx, ny) indexed ``[ix, iy]``:
        ``elevation_m`` (float32, NaN = never seen), ``credibility`` (float32, [0, 1]),
        ``occupancy`` (float32, highest occupancy in the column of the final base-map window,
        NaN outside it), ``t_ns`` (int64, time of the data, int64 min = never) and
        ``classified`` (bool: elevation known and credibility >= ``cred_min``).
    geometry : MapGeometry
        Where the cells of `maps` are.
    layers : dict of str to ndarray
        Every layer of ``map.aig`` as stored: the 3D base map (``base/occ``, ``base/cred``,
        ...) and the global map's tiles (``global/...``); docs/map-format.md.
    meta : dict
        The meta dict of ``map.aig`` (geometry of both maps, the grid config, provenance).
    summary : dict
        ``summary.json``.
    decisions : pandas.DataFrame
        One row per foothold decision, the columns of ``decisions.csv`` (docs/footholds.md).
    foot_maps : dict of str to ndarray, or None
        The foot map of every decision (``footholds.aig``), None when absent.
    cred_min : float
        The classification threshold the map was built with.
    """

    path: Path
    maps: dict[str, np.ndarray]
    geometry: MapGeometry
    layers: dict[str, np.ndarray]
    meta: dict[str, Any]
    summary: dict[str, Any]
    decisions: pd.DataFrame
    foot_maps: dict[str, np.ndarray] | None
    cred_min: float

    @property
    def provenance(self) -> dict[str, str]:
        """Return the hashes of the log, config and rules, and the tool version."""
        return dict(self.meta.get("provenance", {}))

    def __repr__(self) -> str:
        nx, ny = self.geometry.shape
        return (f"Build({str(self.path)!r}: {nx} x {ny} cells of {self.geometry.resolution_m:g}"
                f" m, {int(self.maps['classified'].sum())} classified, "
                f"{len(self.decisions)} decisions)")


def open_build(path: str | os.PathLike[str]) -> Build:
    """Return the build in directory `path`: its maps, geometry, decisions and summary.

    Parameters
    ----------
    path : path
        The output directory of ``aigtool build`` (or of :func:`build`).

    Returns
    -------
    Build
        See :class:`Build`.

    Raises
    ------
    aigtool.errors.AigtoolError
        `path` is not a build directory, or one of its files is corrupt (the message names it).

    Examples
    --------
    >>> import aigtool
    >>> b = aigtool.open_build("aigtool-out/parcours")        # doctest: +SKIP
    >>> b.maps["elevation_m"].shape, b.geometry.resolution_m  # doctest: +SKIP
    ((219, 160), 0.05)
    >>> b.decisions.groupby("leg").cred_L.mean().round(2)      # doctest: +SKIP
    """
    import pandas as pd

    from aigtool.report.buildview import read_build
    from aigtool.report.decisions import COLUMNS

    view = read_build(path)
    maps = {"elevation_m": view.elevation_m, "credibility": view.credibility,
            "occupancy": view.occupancy, "t_ns": view.t_ns, "classified": view.classified()}
    shape = (int(view.elevation_m.shape[0]), int(view.elevation_m.shape[1]))
    # Map heights and cells are in the world frame odom (docs/map-format.md).
    geometry = MapGeometry(view.resolution_m, view.gx0, view.gy0, shape, "odom")
    decisions = pd.DataFrame(view.decisions, columns=list(COLUMNS))
    return Build(view.path, maps, geometry, view.layers, view.meta, view.summary, decisions,
                 view.foot_maps, view.cred_min)
