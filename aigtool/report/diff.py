"""Comparison of two `.aig` maps for CI (`aigtool diff`): what differs, by how much, and where.

Two maps are compared at two levels:

- **2D**: the combined raster of each map (global map overlaid with the base map's window, the
  rule of :func:`aigtool.grid.globalmap.combined_raster`), over the union of both maps' boxes.
  A cell differs when it is defined (finite elevation) in one map only, when both heights
  differ by more than `tol_height_m`, or when the credibilities differ by more than `tol_cred`.
- **3D**: the base-map layers ``base/occ`` and ``base/cred`` within `tol_cred` (both are
  unitless in [0, 1]), and with `exact` also ``base/count``, ``base/t_last_ns`` and
  ``base/sensor_mask``, exactly. Cells are matched by their world cell index, over the union of
  both windows; a cell outside a map's window counts as never measured (occ 0.5, cred 0, count
  0, ...). Skipped (not a difference) when one map holds no base map.

`exact` sets both tolerances to 0 and additionally requires every layer of the file to be equal
bit for bit (same names, dtypes, shapes and bytes; NaN payloads included) and the meta to be
equal, provenance excepted unless `provenance` is asked for.

Geometry: maps of different geometry (2D or 3D resolution, base-map shape or window origin) are
**different, not an error**: the summary lists the geometry differences and, where the
resolutions agree, the cell comparison still runs over the union of the windows.

The 2D raster is computed here with numpy from the layers (no numba, no gain table): a test pins
it to :func:`~aigtool.grid.globalmap.combined_raster` on real builds.

No terminal I/O: :func:`format_summary` returns the text the CLI prints, and
:func:`write_diff_png` writes the picture (deterministic bytes, as in :mod:`aigtool.report.png`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import DiffConfig
from aigtool.errors import MapFileError
from aigtool.grid.basemap import BaseMap
from aigtool.grid.elevation import T_NEVER_NS
from aigtool.grid.globalmap import GlobalMap, Raster, combined_raster, default_box
from aigtool.report.files import load_map, write_bytes_atomic

__all__ = [
    "BASE_FIELDS", "DEFAULT_TOL_CRED", "DEFAULT_TOL_HEIGHT_M", "Diff2D", "Diff3D", "FieldDiff",
    "MapDiff", "compare_maps", "diff_files", "format_summary", "load_diff_input", "map_raster",
    "resolve_map_path", "write_diff_png"]

DEFAULT_TOL_HEIGHT_M = DiffConfig().tol_height_m
"""Default height tolerance: 1 mm, a tenth of the 1 cm height cell (a real change moves a
surface by at least one cell, i.e. 10 mm; float noise across platforms is far below 1 mm)."""
DEFAULT_TOL_CRED = DiffConfig().tol_cred
"""Default tolerance of credibility and occupancy (unitless, in [0, 1])."""

MAP_FILE_NAME = "map.aig"
"""The map file inside a build directory."""

BASE_FIELDS: tuple[tuple[str, Any], ...] = (
    ("occ", 0.5), ("cred", 0.0), ("count", 0), ("t_last_ns", int(T_NEVER_NS)),
    ("sensor_mask", 0))
"""Base-map layers (without the ``base/`` prefix) and the value of a never-measured cell."""
MAX_BOX_CELLS = 16 * 1024 * 1024
"""Largest union box (2D cells, or 3D columns) compared densely: 4096 x 4096 cells, 205 m square
at 5 cm. Maps further apart than that are reported as a geometry difference, uncompared, rather
than allocating gigabytes for two maps that share nothing."""
_TOLERANT_FIELDS = ("occ", "cred")
_META_IGNORED = ("provenance", "aigtool")  # what made the map, not what the map is


# ---------------------------------------------------------------- results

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


# ---------------------------------------------------------------- input

def resolve_map_path(path: str | os.PathLike[str]) -> Path:
    """Return the map file for `path`: the file itself, or ``map.aig`` inside a build directory.

    Raises
    ------
    MapFileError
        `path` does not exist, or is a directory without ``map.aig``.
    """
    p = Path(path)
    if p.is_dir():
        f = p / MAP_FILE_NAME
        if not f.is_file():
            raise MapFileError(f"{p}: no {MAP_FILE_NAME} in this directory (expected an .aig "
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
class _Window:
    origin: tuple[int, int, int]
    shape: tuple[int, int, int]
    resolution_m: tuple[float, float, float]
    occ_min: float


def _base_window(layers: Mapping[str, np.ndarray], meta: Mapping[str, Any],
                 source: str) -> _Window | None:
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
    return _Window(origin, shape, res, occ_min)  # type: ignore[arg-type]


def _maps(layers: Mapping[str, np.ndarray], meta: Mapping[str, Any],
          source: str) -> tuple[GlobalMap, BaseMap | None]:
    """Return the global map and (when the file has one) the base map of a map file."""
    gmap = GlobalMap.from_layers(layers, meta, source=source)
    if _base_window(layers, meta, source) is None:
        return gmap, None
    # the gain table only serves measurements; comparing maps integrates none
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
    gmap, bmap = _maps(layers, meta, source)
    return combined_raster(gmap, bmap, box=box)


# ---------------------------------------------------------------- comparison

def _centre_xy(gx: int, gy: int, res: float) -> tuple[float, float]:
    return ((gx + 0.5) * res, (gy + 0.5) * res)


def _compare_2d(la: Mapping[str, np.ndarray], ma: Mapping[str, Any], na: str,
                lb: Mapping[str, np.ndarray], mb: Mapping[str, Any], nb: str,
                tol_h: float, tol_c: float, exact: bool) -> Diff2D | None:
    """Return the 2D comparison over the union box, None when that box is over MAX_BOX_CELLS."""
    (ga, ba), (gb, bb) = _maps(la, ma, na), _maps(lb, mb, nb)
    boxes = [b for b in (default_box(ga, ba), default_box(gb, bb)) if b is not None]
    box = ((min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
            max(b[3] for b in boxes)) if boxes else (0, 0, 0, 0))
    n_box = (box[2] - box[0]) * (box[3] - box[1])
    if n_box > MAX_BOX_CELLS:
        return None
    ra = combined_raster(ga, ba, box=box)
    rb = combined_raster(gb, bb, box=box)
    res = ra.resolution_m
    ea, eb = ra.elevation_m.astype(np.float64), rb.elevation_m.astype(np.float64)
    ca, cb = ra.credibility.astype(np.float64), rb.credibility.astype(np.float64)
    da, db = np.isfinite(ea), np.isfinite(eb)
    both = da & db
    dh = np.where(both, eb - ea, np.nan)
    adh = np.where(both, np.abs(dh), -1.0)
    height = adh > tol_h
    dc = np.abs(cb - ca)
    cred = dc > tol_c
    if exact:
        # Bit patterns, so that -0.0 vs 0.0 or two NaN payloads count as well.
        height |= both & (ra.elevation_m.view(np.uint32) != rb.elevation_m.view(np.uint32))
        cred |= ra.credibility.view(np.uint32) != rb.credibility.view(np.uint32)
        cred |= ra.t_ns != rb.t_ns
    a_only, b_only = da & ~db, db & ~da
    differ = height | cred | a_only | b_only
    kind = np.zeros(ea.shape, dtype=np.uint8)
    kind[both] = 1
    kind[cred & ~height] = 3
    kind[height] = 2
    kind[a_only] = 4
    kind[b_only] = 5

    def where(flat_index: int) -> tuple[float, float]:
        i, j = np.unravel_index(flat_index, ea.shape)
        return _centre_xy(box[0] + int(i), box[1] + int(j), res)

    max_h = max_h_at = max_h_ab = None
    if height.any():
        k = int(np.argmax(adh))
        max_h, max_h_at = float(adh.flat[k]), where(k)
        max_h_ab = (float(ea.flat[k]), float(eb.flat[k]))
    max_c = max_c_at = max_c_ab = None
    if cred.any():
        k = int(np.argmax(np.where(cred, dc, -1.0)))
        max_c, max_c_at = float(dc.flat[k]), where(k)
        max_c_ab = (float(ca.flat[k]), float(cb.flat[k]))
    mismatch = a_only | b_only
    first = where(int(np.argmax(mismatch))) if mismatch.any() else None
    return Diff2D(
        gx0=box[0], gy0=box[1], resolution_m=res, n_box=int(ea.size),
        n_compared=int((da | db).sum()), n_differ=int(differ.sum()), n_height=int(height.sum()),
        n_a_only=int(a_only.sum()), n_b_only=int(b_only.sum()), n_cred=int(cred.sum()),
        max_height_m=max_h if max_h is not None else float(max(adh.max(initial=0.0), 0.0)),
        max_height_at_m=max_h_at, max_height_ab_m=max_h_ab,
        max_cred=max_c if max_c is not None else float(dc.max(initial=0.0)),
        max_cred_at_m=max_c_at, max_cred_ab=max_c_ab, first_mismatch_at_m=first,
        dh_m=dh, kind=kind)


def _sample(arr: np.ndarray, origin: tuple[int, ...], box_origin: tuple[int, ...],
            box_shape: tuple[int, ...], fill: Any) -> np.ndarray:
    """Return `arr` (placed at cell `origin`) on the box, `fill` where it has no cells."""
    out = np.full(box_shape, fill, dtype=arr.dtype)
    lo = [max(o, b) for o, b in zip(origin, box_origin, strict=True)]
    hi = [min(o + n, b + m) for o, n, b, m in zip(origin, arr.shape, box_origin, box_shape,
                                                    strict=True)]
    if all(h > low for low, h in zip(lo, hi, strict=True)):
        dst = tuple(slice(low - b, h - b) for low, h, b in zip(lo, hi, box_origin, strict=True))
        src = tuple(slice(low - o, h - o) for low, h, o in zip(lo, hi, origin, strict=True))
        out[dst] = arr[src]
    return out


def _field_delta(a: np.ndarray, b: np.ndarray, tol: float, exact: bool
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Return (|b - a| as float64, mask of cells that differ)."""
    if a.dtype.kind == "f":
        d = np.abs(b.astype(np.float64) - a.astype(np.float64))
        if exact:
            bits = np.dtype(f"u{a.dtype.itemsize}")
            return d, a.view(bits) != b.view(bits)
        return d, d > tol
    # Integers: exact only. int64 times would overflow a subtraction near t_never; compare first.
    ne = a != b
    d = np.zeros(a.shape, dtype=np.float64)
    d[ne] = np.abs(b[ne].astype(np.float64) - a[ne].astype(np.float64))
    return d, ne


def _compare_3d(la: Mapping[str, np.ndarray], wa: _Window, lb: Mapping[str, np.ndarray],
                wb: _Window, tol_c: float, exact: bool) -> Diff3D | None:
    """Return the 3D comparison over both windows, None when their xy union is too large."""
    names = [n for n, _ in BASE_FIELDS] if exact else list(_TOLERANT_FIELDS)
    fills = dict(BASE_FIELDS)
    # Pass 1 covers A's window, pass 2 the cells of B's window outside A's.
    passes: list[tuple[tuple[int, int, int], tuple[int, int, int], np.ndarray | None]] = [
        (wa.origin, wa.shape, None)]
    if wa.origin != wb.origin or wa.shape != wb.shape:
        in_a = _sample(np.ones(wa.shape, dtype=bool), wa.origin, wb.origin, wb.shape, False)
        passes.append((wb.origin, wb.shape, ~in_a))
    ux0, uy0 = min(wa.origin[0], wb.origin[0]), min(wa.origin[1], wb.origin[1])
    ux1 = max(wa.origin[0] + wa.shape[0], wb.origin[0] + wb.shape[0])
    uy1 = max(wa.origin[1] + wa.shape[1], wb.origin[1] + wb.shape[1])
    if (ux1 - ux0) * (uy1 - uy0) > MAX_BOX_CELLS:
        return None
    columns = np.zeros((ux1 - ux0, uy1 - uy0), dtype=np.int64)
    res = wa.resolution_m
    best: dict[str, tuple[int, float, tuple[float, float, float] | None, Any, Any]] = {
        n: (0, 0.0, None, None, None) for n in names}
    n_compared = n_differ = 0
    for origin, shape, keep in passes:
        any_diff = np.zeros(shape, dtype=bool)
        for name in names:
            key = "base/" + name
            a = _sample(la[key], wa.origin, origin, shape, fills[name])
            b = _sample(lb[key], wb.origin, origin, shape, fills[name])
            d, ne = _field_delta(a, b, tol_c, exact)
            if keep is not None:
                ne &= keep
                d = np.where(keep, d, 0.0)
            any_diff |= ne
            count, max_abs, at, va, vb = best[name]
            count += int(ne.sum())
            if ne.any():
                k = int(np.argmax(np.where(ne, d, -1.0)))
                if d.flat[k] > max_abs or at is None:
                    i, j, m = np.unravel_index(k, shape)
                    at = ((origin[0] + int(i) + 0.5) * res[0], (origin[1] + int(j) + 0.5) * res[1],
                          (origin[2] + int(m) + 0.5) * res[2])
                    max_abs, va, vb = float(d.flat[k]), a.flat[k].item(), b.flat[k].item()
            best[name] = (count, max_abs, at, va, vb)
        n_compared += int(keep.sum()) if keep is not None else int(np.prod(shape))
        n_differ += int(any_diff.sum())
        per_col = any_diff.sum(axis=2)
        columns[origin[0] - ux0:origin[0] - ux0 + shape[0],
                origin[1] - uy0:origin[1] - uy0 + shape[1]] += per_col
    fields = tuple(FieldDiff(n, *best[n]) for n in names)
    return Diff3D(n_compared, n_differ, fields, columns, ux0, uy0, res)


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for k in sorted(obj):
            out.update(_flatten(obj[k], f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: obj}


def _compare_layers(la: Mapping[str, np.ndarray], lb: Mapping[str, np.ndarray]) -> list[str]:
    out = []
    for name in sorted(set(la) | set(lb)):
        if name not in lb:
            out.append(f"{name}: only in A")
        elif name not in la:
            out.append(f"{name}: only in B")
        else:
            a, b = la[name], lb[name]
            if a.dtype != b.dtype or a.shape != b.shape:
                out.append(f"{name}: {a.dtype.str} {list(a.shape)} vs {b.dtype.str} "
                           f"{list(b.shape)}")
            else:
                bits = np.dtype(f"u{a.dtype.itemsize}") if a.dtype.itemsize in (1, 2, 4, 8) \
                    else None
                ne = (a.view(bits) != b.view(bits)) if bits is not None else (a != b)
                n = int(np.count_nonzero(ne))
                if n:
                    out.append(f"{name}: {n} of {a.size} elements differ")
    return out


def _compare_meta(ma: Mapping[str, Any], mb: Mapping[str, Any], provenance: bool) -> list[str]:
    ignored = () if provenance else _META_IGNORED
    fa = _flatten({k: v for k, v in ma.items() if k not in ignored})
    fb = _flatten({k: v for k, v in mb.items() if k not in ignored})
    out = []
    for key in sorted(set(fa) | set(fb)):
        va, vb = fa.get(key, "<missing>"), fb.get(key, "<missing>")
        if va != vb:
            out.append(f"{key}: {va!r} vs {vb!r}")
    return out


def compare_maps(la: Mapping[str, np.ndarray], ma: Mapping[str, Any],
                 lb: Mapping[str, np.ndarray], mb: Mapping[str, Any], *,
                 tol_height_m: float = DEFAULT_TOL_HEIGHT_M, tol_cred: float = DEFAULT_TOL_CRED,
                 exact: bool = False, provenance: bool = False, a_name: str = "A",
                 b_name: str = "B") -> MapDiff:
    """Return how map B differs from map A (layers and meta as :func:`load_map` returns them).

    Parameters
    ----------
    la, ma, lb, mb
        Layers and meta of maps A and B (maps written by ``aigtool build``).
    tol_height_m : float
        Largest height difference (metres) that still counts as equal, >= 0.
    tol_cred : float
        Largest credibility (2D and 3D) and occupancy (3D) difference that counts as equal.
    exact : bool
        Tolerances 0, every layer bit for bit, meta equal (see the module docstring).
    provenance : bool
        Also compare meta ``provenance`` and ``aigtool`` (input, config, rules hashes and tool
        version); otherwise they are ignored.
    a_name, b_name : str
        Names of the maps for messages (file paths).

    Raises
    ------
    ValueError
        A tolerance is negative or not finite.
    MapFileError
        A map's layers or meta are inconsistent (names the map).
    """
    for name, tol in (("tol_height_m", tol_height_m), ("tol_cred", tol_cred)):
        if not (math.isfinite(tol) and tol >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {tol!r}")
    if exact:
        tol_height_m = tol_cred = 0.0
    geometry: list[str] = []
    notes: list[str] = []
    ra = float(GlobalMap.from_layers(la, ma, source=a_name).resolution_m)
    rb = float(GlobalMap.from_layers(lb, mb, source=b_name).resolution_m)
    map2d = None
    if math.isclose(ra, rb, rel_tol=1e-12):
        map2d = _compare_2d(la, ma, a_name, lb, mb, b_name, tol_height_m, tol_cred, exact)
        if map2d is None:
            geometry.append(f"2D maps too far apart (union box over {MAX_BOX_CELLS} cells): "
                            f"cells not compared")
    else:
        geometry.append(f"2D resolution {ra:g} m vs {rb:g} m: cells not compared")
    wa, wb = _base_window(la, ma, a_name), _base_window(lb, mb, b_name)
    map3d = None
    if wa is None or wb is None:
        if wa is not None or wb is not None:
            notes.append(f"base map only in {'A' if wa is not None else 'B'}: "
                         f"3D layers not compared")
    elif not all(math.isclose(x, y, rel_tol=1e-12)
                 for x, y in zip(wa.resolution_m, wb.resolution_m, strict=True)):
        geometry.append(f"base map resolution {list(wa.resolution_m)} m vs "
                        f"{list(wb.resolution_m)} m: 3D cells not compared")
    else:
        if wa.shape != wb.shape:
            geometry.append(f"base map shape {list(wa.shape)} vs {list(wb.shape)}")
        if wa.origin != wb.origin:
            geometry.append(f"base map window origin (cell index) {list(wa.origin)} vs "
                            f"{list(wb.origin)}")
        map3d = _compare_3d(la, wa, lb, wb, tol_cred, exact)
        if map3d is None:
            geometry.append(f"base map windows too far apart (union over {MAX_BOX_CELLS} "
                            f"columns): 3D cells not compared")
    layers = _compare_layers(la, lb) if exact else []
    meta = _compare_meta(ma, mb, provenance) if exact else []
    if provenance and not exact:
        meta = [m for m in _compare_meta(ma, mb, True) if m.split(".")[0] in _META_IGNORED]
    return MapDiff(a_name, b_name, tol_height_m, tol_cred, exact, provenance, tuple(geometry),
                   map2d, map3d, tuple(layers), tuple(meta), tuple(notes))


def model_of(meta: Mapping[str, Any]) -> str:
    """Return the cell model a map was built with (meta ``model.name``; none recorded: "aig")."""
    m = meta.get("model")
    return str(m.get("name", "aig")) if isinstance(m, Mapping) else "aig"


def diff_files(a: str | os.PathLike[str], b: str | os.PathLike[str], *,
               tol_height_m: float = DEFAULT_TOL_HEIGHT_M, tol_cred: float = DEFAULT_TOL_CRED,
               exact: bool = False, provenance: bool = False,
               any_model: bool = False) -> MapDiff:
    """Return the comparison of the maps at `a` and `b` (.aig files or build directories).

    Maps of two different cell models (docs/models.md) are refused unless `any_model`: their
    occupancy and credibility mean different things.

    Raises
    ------
    MapFileError
        Either input is missing, unreadable, corrupt, truncated, a directory without
        ``map.aig``, or not a map of ``aigtool build``; the message names the file; or the
        maps are of different models without `any_model`.
    """
    la, ma, na = load_diff_input(a)
    lb, mb, nb = load_diff_input(b)
    if not any_model and model_of(ma) != model_of(mb):
        raise MapFileError(f"{na} is a map of model '{model_of(ma)}', {nb} of model "
                           f"'{model_of(mb)}': give --any-model to compare maps of two models")
    return compare_maps(la, ma, lb, mb, tol_height_m=tol_height_m, tol_cred=tol_cred,
                        exact=exact, provenance=provenance, a_name=na, b_name=nb)


# ---------------------------------------------------------------- summary text

def _cells(n: int) -> str:
    return f"{n} cell" if n == 1 else f"{n} cells"


def _mm(v_m: float) -> str:
    return f"{v_m * 1000:.3f} mm"


def _xy(p: tuple[float, float] | None) -> str:
    return "-" if p is None else f"x={p[0]:.3f} y={p[1]:.3f} m"


def _xyz(p: tuple[float, float, float] | None) -> str:
    return "-" if p is None else f"x={p[0]:.3f} y={p[1]:.3f} z={p[2]:.3f} m"


def _num(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def format_summary(d: MapDiff) -> str:
    """Return the text summary of a comparison (what `aigtool diff` prints on stdout).

    First line: ``A: <file>``, second ``B: <file>``, third the verdict. When the maps differ,
    then per level the number of differing cells and the largest differences with the world
    position (cell centre, frame ``odom``) where they occur.
    """
    tol = ("exact (every layer bit for bit)" if d.exact else
           f"height {_mm(d.tol_height_m)}, credibility/occupancy {d.tol_cred:g}")
    lines = [f"A: {d.a_name}", f"B: {d.b_name}"]
    lines.append(f"{'equal' if d.equal else 'DIFFERENT'} (tolerance: {tol})")
    m2 = d.map2d
    if m2 is not None:
        lines.append(f"2D map: {m2.n_differ} of {m2.n_compared} defined cells differ "
                     f"(box {m2.kind.shape[0]} x {m2.kind.shape[1]} cells of "
                     f"{m2.resolution_m:g} m)")
        if m2.n_height or not d.equal:
            ab = ("" if m2.max_height_ab_m is None else
                  f" (A {m2.max_height_ab_m[0]:.4f} m, B {m2.max_height_ab_m[1]:.4f} m)")
            lines.append(f"  height:      {_cells(m2.n_height)} beyond tolerance, largest |B-A| "
                         f"{_mm(m2.max_height_m)} at {_xy(m2.max_height_at_m)}{ab}")
            lines.append(f"  defined:     {_cells(m2.n_a_only)} in A only, {m2.n_b_only} in B "
                         f"only; first at {_xy(m2.first_mismatch_at_m)}")
            ab = ("" if m2.max_cred_ab is None else
                  f" (A {m2.max_cred_ab[0]:.4f}, B {m2.max_cred_ab[1]:.4f})")
            lines.append(f"  credibility: {_cells(m2.n_cred)} beyond tolerance, largest |B-A| "
                         f"{m2.max_cred:.6g} at {_xy(m2.max_cred_at_m)}{ab}")
    m3 = d.map3d
    if m3 is not None:
        lines.append(f"3D base map: {m3.n_differ} of {m3.n_compared} cells differ")
        if not d.equal:
            for f in m3.fields:
                vals = "" if f.at_m is None else f" (A {_num(f.a)}, B {_num(f.b)})"
                lines.append(f"  {f.name + ':':<12} {_cells(f.n_cells)}, largest |B-A| "
                             f"{f.max_abs:.6g} at {_xyz(f.at_m)}{vals}")
    for g in d.geometry:
        lines.append(f"geometry: {g}")
    for item in d.layers:
        lines.append(f"layer {item}")
    for item in d.meta:
        lines.append(f"meta {item}")
    for n in d.notes:
        lines.append(f"note: {n}")
    return "\n".join(lines)


# ---------------------------------------------------------------- picture

_KIND_COLORS = {0: "#ffffff", 1: "#d9d9d9", 3: "#ff7f0e", 4: "#000000", 5: "#e377c2"}
_KIND_LABELS = {1: "equal", 3: "credibility only", 4: "defined in A only",
                5: "defined in B only"}


RING_MAX_CELLS = 500
"""Up to this many differing cells are also circled, so that a single 5 cm cell is visible."""


def _ring_cells(ax: Any, mask: np.ndarray, gx0: int, gy0: int, rx: float, ry: float) -> None:
    if not mask.any() or int(mask.sum()) > RING_MAX_CELLS:
        return
    i, j = np.nonzero(mask)  # C order: deterministic
    ax.scatter((gx0 + i + 0.5) * rx, (gy0 + j + 0.5) * ry, s=80, facecolors="none",
               edgecolors="black", linewidths=0.8)


def write_diff_png(path: str | os.PathLike[str], d: MapDiff, *, force: bool = False) -> Path:
    """Return `path` after writing a picture of where the maps differ (PNG, deterministic).

    Left: the 2D map, cells coloured by B - A height where it is beyond tolerance (diverging
    scale, red = B higher), grey where equal, orange where only the credibility differs, black /
    pink where defined in A / B only, white where undefined in both; a cross marks the largest
    height difference, and up to :data:`RING_MAX_CELLS` differing cells are circled. Right (when
    the base maps were compared): differing 3D cells per column.
    Axes in world metres (frame ``odom``), x right, y up.

    Raises
    ------
    OutputError
        The file exists without `force`, or cannot be written.
    """
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize, to_rgba
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from aigtool.report.png import DPI, _default_style, _png_bytes

    m2, m3 = d.map2d, d.map3d
    panels = int(m2 is not None) + int(m3 is not None)
    with _default_style():
        fig = Figure(figsize=(6.5 * max(panels, 1), 6.0), dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, max(panels, 1), squeeze=False)[0]
        k = 0
        if m2 is not None:
            ax = axes[k]
            k += 1
            rgba = np.zeros((*m2.kind.shape, 4), dtype=np.float64)
            for kind, color in _KIND_COLORS.items():
                rgba[m2.kind == kind] = to_rgba(color)
            hot = m2.kind == 2
            vmax = float(np.nanmax(np.abs(m2.dh_m[hot]))) if hot.any() else 0.0
            vmax = max(vmax, d.tol_height_m, 1e-6)
            norm = Normalize(vmin=-vmax, vmax=vmax)
            cmap = mpl.colormaps["RdBu_r"]
            if hot.any():
                rgba[hot] = cmap(norm(m2.dh_m[hot]))
            res = m2.resolution_m
            x0, y0 = m2.gx0 * res, m2.gy0 * res
            nx, ny = m2.kind.shape
            extent = (x0, x0 + max(nx, 1) * res, y0, y0 + max(ny, 1) * res)
            if m2.kind.size:
                ax.imshow(rgba.transpose(1, 0, 2), origin="lower", extent=extent,
                          interpolation="nearest", aspect="equal")
            else:
                ax.set_aspect("equal")
            _ring_cells(ax, m2.kind >= 2, m2.gx0, m2.gy0, res, res)
            if m2.max_height_at_m is not None:
                ax.plot([m2.max_height_at_m[0]], [m2.max_height_at_m[1]], marker="x",
                        color="black", markersize=9, linestyle="none",
                        label=f"largest |B-A| {_mm(m2.max_height_m)}")
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
            handles = [Patch(facecolor=_KIND_COLORS[i], edgecolor="0.5", label=lab)
                       for i, lab in _KIND_LABELS.items()]
            handles += ax.get_legend_handles_labels()[0]
            ax.legend(handles=handles, loc="upper right", fontsize="small")
            ax.set_title(f"2D map: {m2.n_differ} of {m2.n_compared} cells differ")
            ax.set_xlabel("x [m] (odom)")
            ax.set_ylabel("y [m] (odom)")
            from matplotlib.cm import ScalarMappable
            cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
            fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax).set_label(
                "height B - A [m]")
        if m3 is not None:
            ax = axes[k]
            rx, ry = m3.resolution_m[0], m3.resolution_m[1]
            counts = m3.column_counts
            x0, y0 = m3.gx0 * rx, m3.gy0 * ry
            extent = (x0, x0 + counts.shape[0] * rx, y0, y0 + counts.shape[1] * ry)
            cmap = mpl.colormaps["Reds"].with_extremes(under="white")
            top = max(int(counts.max(initial=0)), 1)
            image = ax.imshow(counts.T.astype(np.float64), origin="lower", extent=extent,
                              interpolation="nearest", aspect="equal", cmap=cmap,
                              norm=Normalize(vmin=0.5, vmax=max(top, 1) + 0.5))
            _ring_cells(ax, counts > 0, m3.gx0, m3.gy0, rx, ry)
            ax.set_title(f"3D base map: {_cells(m3.n_differ)} differ")
            ax.set_xlabel("x [m] (odom)")
            ax.set_ylabel("y [m] (odom)")
            cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
            fig.colorbar(image, cax=cax).set_label("differing cells per column")
        if panels == 0:
            axes[0].set_axis_off()
            axes[0].text(0.5, 0.5, "nothing compared (geometry differs)", ha="center",
                         va="center", transform=axes[0].transAxes)
        fig.suptitle(f"aigtool diff: {'equal' if d.equal else 'different'}")
    return write_bytes_atomic(path, _png_bytes(fig), force)
