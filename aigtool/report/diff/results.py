"""What a comparison of two maps finds: the result types of `aigtool diff`, and its limits."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import DiffConfig
from aigtool.grid.elevation import T_NEVER_NS

__all__ = ["BASE_FIELDS", "DEFAULT_TOL_CRED", "DEFAULT_TOL_HEIGHT_M", "MAX_BOX_CELLS", "Diff2D",
           "Diff3D", "FieldDiff", "MapDiff"]

DEFAULT_TOL_HEIGHT_M = DiffConfig().tol_height_m
"""Default height tolerance: 1 mm, a tenth of the 1 cm height cell (a real change moves a
surface by at least one cell, i.e. 10 mm; float noise across platforms is far below 1 mm)."""
DEFAULT_TOL_CRED = DiffConfig().tol_cred
"""Default tolerance of credibility and occupancy (unitless, in [0, 1])."""

BASE_FIELDS: tuple[tuple[str, Any], ...] = (
    ("occ", 0.5), ("cred", 0.0), ("count", 0), ("t_last_ns", int(T_NEVER_NS)),
    ("sensor_mask", 0))
"""Base-map layers (without the ``base/`` prefix) and the value of a never-measured cell."""
MAX_BOX_CELLS = 16 * 1024 * 1024
"""Largest union box (2D cells, or 3D columns) compared densely: 4096 x 4096 cells, 205 m square
at 5 cm. Maps further apart than that are reported as a geometry difference, uncompared, rather
than allocating gigabytes for two maps that share nothing."""


@dataclass(frozen=True)
class FieldDiff:
    """How one base-map layer differs.

    Attributes
    ----------
    name : str
        Layer name without prefix (``occ``, ``cred``, ``count``, ...).
    n_cells : int
        Number of cells whose values differ beyond the tolerance.
    max_abs : float
        Largest absolute difference over all compared cells (0 if none).
    at_m : (float, float, float) or None
        World centre (x, y, z in metres, frame ``odom``) of the cell with `max_abs`
        (the first one in x, y, z index order), None when nothing differs.
    a, b : float or None
        The values of A and B there.
    """

    name: str
    n_cells: int
    max_abs: float
    at_m: tuple[float, float, float] | None
    a: float | None
    b: float | None


@dataclass(frozen=True)
class Diff2D:
    """How the combined 2D maps differ (over the union box of both).

    Attributes
    ----------
    gx0, gy0 : int
        Cell index of element [0, 0] of the arrays.
    resolution_m : float
        Cell side in metres.
    n_box : int
        Cells in the union box.
    n_compared : int
        Cells defined in at least one map.
    n_differ : int
        Cells that differ in any way (height, definedness, credibility; with `exact` also time).
    n_height : int
        Cells defined in both whose heights differ by more than the tolerance.
    n_a_only, n_b_only : int
        Cells defined in A only / in B only.
    n_cred : int
        Cells whose credibilities differ by more than the tolerance.
    max_height_m : float
        Largest |B - A| height over the cells defined in both (0 if none).
    max_height_at_m : (float, float) or None
        World centre x, y (metres) of that cell, None when no height differs.
    max_height_ab_m : (float, float) or None
        Heights of A and B there.
    max_cred : float
        Largest |B - A| credibility (undefined cells count 0).
    max_cred_at_m : (float, float) or None
        World centre x, y of that cell, None when no credibility differs.
    max_cred_ab : (float, float) or None
        Credibilities of A and B there.
    first_mismatch_at_m : (float, float) or None
        World centre x, y of the first cell (index order) defined in one map only.
    dh_m : ndarray, shape (bx, by), float64
        B - A height where both are defined, NaN elsewhere.
    kind : ndarray, shape (bx, by), uint8
        0 undefined in both, 1 equal, 2 height differs, 3 credibility (or time) differs only,
        4 defined in A only, 5 defined in B only.
    classified_a, classified_b : ndarray, shape (bx, by), bool
        Where each map's cell is classified (defined, ``cred >= cred_min`` of that map's
        build); empty when not computed.
    cred_min_ab : (float, float) or None
        Each map's ``cred_min`` (meta ``base.grid.cred_min``; None when a map lacks it).
    """

    gx0: int
    gy0: int
    resolution_m: float
    n_box: int
    n_compared: int
    n_differ: int
    n_height: int
    n_a_only: int
    n_b_only: int
    n_cred: int
    max_height_m: float
    max_height_at_m: tuple[float, float] | None
    max_height_ab_m: tuple[float, float] | None
    max_cred: float
    max_cred_at_m: tuple[float, float] | None
    max_cred_ab: tuple[float, float] | None
    first_mismatch_at_m: tuple[float, float] | None
    dh_m: npt.NDArray[np.float64] = field(repr=False)
    kind: npt.NDArray[np.uint8] = field(repr=False)
    classified_a: npt.NDArray[np.bool_] = field(repr=False,
                                                default_factory=lambda: np.zeros((0, 0), bool))
    classified_b: npt.NDArray[np.bool_] = field(repr=False,
                                                default_factory=lambda: np.zeros((0, 0), bool))
    cred_min_ab: tuple[float, float] | None = None


@dataclass(frozen=True)
class Diff3D:
    """How the base maps differ, per layer, over the union of both windows.

    Attributes
    ----------
    n_compared : int
        Cells in the union of both windows.
    n_differ : int
        Cells differing in any compared layer.
    fields : tuple of FieldDiff
        One per compared layer (occ, cred; with `exact` all five).
    column_counts : ndarray, shape (bx, by), int64
        Differing cells per column over the union xy box of both windows.
    gx0, gy0 : int
        Column index of element [0, 0] of `column_counts`.
    resolution_m : (float, float, float)
        Cell size x, y, z in metres.
    """

    n_compared: int
    n_differ: int
    fields: tuple[FieldDiff, ...]
    column_counts: npt.NDArray[np.int64] = field(repr=False)
    gx0: int = 0
    gy0: int = 0
    resolution_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MapDiff:
    """The result of comparing map A with map B.

    Attributes
    ----------
    a_name, b_name : str
        Where A and B came from (for the summary).
    tol_height_m, tol_cred : float
        Tolerances used (0 with `exact`).
    exact : bool
        Whether every layer had to be equal bit for bit.
    provenance : bool
        Whether the provenance (meta ``provenance`` and ``aigtool``) was compared.
    geometry : tuple of str
        Geometry differences, one readable line each (any makes the maps differ).
    map2d : Diff2D or None
        The 2D comparison; None when the 2D resolutions differ.
    map3d : Diff3D or None
        The 3D comparison; None when skipped (see `notes`).
    layers : tuple of str
        With `exact`: one line per layer that is not bit-for-bit equal (or exists in one file).
    meta : tuple of str
        With `exact`: one line per differing meta key (dotted path).
    notes : tuple of str
        Remarks that do not make the maps differ (e.g. "A has no base map").
    """

    a_name: str
    b_name: str
    tol_height_m: float
    tol_cred: float
    exact: bool
    provenance: bool
    geometry: tuple[str, ...]
    map2d: Diff2D | None
    map3d: Diff3D | None
    layers: tuple[str, ...]
    meta: tuple[str, ...]
    notes: tuple[str, ...]

    @property
    def equal(self) -> bool:
        """Return whether the maps are equal within the tolerances (exit code 0)."""
        return (not self.geometry and not self.layers and not self.meta
                and (self.map2d is None or self.map2d.n_differ == 0)
                and (self.map3d is None or self.map3d.n_differ == 0))
