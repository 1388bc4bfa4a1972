"""The cell-by-cell comparisons of `aigtool diff`: the combined 2D maps and the 3D base maps."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from aigtool.grid.globalmap import combined_raster, default_box
from aigtool.report.diff.inputs import Window, maps_of
from aigtool.report.diff.results import BASE_FIELDS, MAX_BOX_CELLS, Diff2D, Diff3D, FieldDiff

__all__ = ["compare_2d", "compare_3d"]

_TOLERANT_FIELDS = ("occ", "cred")


def _centre_xy(gx: int, gy: int, res: float) -> tuple[float, float]:
    return ((gx + 0.5) * res, (gy + 0.5) * res)


def compare_2d(la: Mapping[str, np.ndarray], ma: Mapping[str, Any], na: str,
               lb: Mapping[str, np.ndarray], mb: Mapping[str, Any], nb: str,
               tol_h: float, tol_c: float, exact: bool) -> Diff2D | None:
    """Return the 2D comparison over the union box, None when that box is over MAX_BOX_CELLS."""
    (ga, ba), (gb, bb) = maps_of(la, ma, na), maps_of(lb, mb, nb)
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
        dh_m=dh, kind=kind, **_classified(ma, mb, da, db, ca, cb))


def _cred_min(meta: Mapping[str, Any]) -> float | None:
    """Return the ``cred_min`` a map was built with (meta ``base.grid.cred_min``), or None."""
    try:
        value = float(meta["base"]["grid"]["cred_min"])
    except (KeyError, TypeError, ValueError):
        return None
    return value if 0.0 <= value <= 1.0 else None


def _classified(ma: Mapping[str, Any], mb: Mapping[str, Any], da: np.ndarray, db: np.ndarray,
                ca: np.ndarray, cb: np.ndarray) -> dict[str, Any]:
    """Return the classified masks of both maps (for the picture), when both know cred_min."""
    ta, tb = _cred_min(ma), _cred_min(mb)
    if ta is None or tb is None:
        return {}
    return {"classified_a": da & (ca >= ta), "classified_b": db & (cb >= tb),
            "cred_min_ab": (ta, tb)}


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


def compare_3d(la: Mapping[str, np.ndarray], wa: Window, lb: Mapping[str, np.ndarray],
               wb: Window, tol_c: float, exact: bool) -> Diff3D | None:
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
