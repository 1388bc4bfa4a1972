"""`aigtool diff`'s verdict: two maps compared as a whole (cells, geometry, layers, meta)."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from aigtool.errors import MapFileError
from aigtool.grid.globalmap import GlobalMap
from aigtool.report.diff.cells import compare_2d, compare_3d
from aigtool.report.diff.inputs import base_window, load_diff_input
from aigtool.report.diff.results import (
    DEFAULT_TOL_CRED,
    DEFAULT_TOL_HEIGHT_M,
    MAX_BOX_CELLS,
    MapDiff,
)

__all__ = ["compare_maps", "diff_files"]

_META_IGNORED = ("provenance", "aigtool")  # what made the map, not what the map is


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
        map2d = compare_2d(la, ma, a_name, lb, mb, b_name, tol_height_m, tol_cred, exact)
        if map2d is None:
            geometry.append(f"2D maps too far apart (union box over {MAX_BOX_CELLS} cells): "
                            f"cells not compared")
    else:
        geometry.append(f"2D resolution {ra:g} m vs {rb:g} m: cells not compared")
    wa, wb = base_window(la, ma, a_name), base_window(lb, mb, b_name)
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
        map3d = compare_3d(la, wa, lb, wb, tol_cred, exact)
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
    """Return the cell model a map was built with (meta ``model.name``; none recorded: "aig").

    Examples
    --------
    >>> model_of({"model": {"name": "logodds", "params": {}}}), model_of({})
    ('logodds', 'aig')
    """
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
