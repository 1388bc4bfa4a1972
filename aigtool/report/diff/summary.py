"""The text `aigtool diff` prints: the verdict, and where and by how much the maps differ."""

from __future__ import annotations

from typing import Any

from aigtool.report.diff.results import MapDiff

__all__ = ["fmt_cells", "fmt_mm", "format_summary"]


def fmt_cells(n: int) -> str:
    return f"{n} cell" if n == 1 else f"{n} cells"


def fmt_mm(v_m: float) -> str:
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
           f"height {fmt_mm(d.tol_height_m)}, credibility/occupancy {d.tol_cred:g}")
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
            lines.append(f"  height:      {fmt_cells(m2.n_height)} beyond tolerance, largest |B-A| "
                         f"{fmt_mm(m2.max_height_m)} at {_xy(m2.max_height_at_m)}{ab}")
            lines.append(f"  defined:     {fmt_cells(m2.n_a_only)} in A only, {m2.n_b_only} in B "
                         f"only; first at {_xy(m2.first_mismatch_at_m)}")
            ab = ("" if m2.max_cred_ab is None else
                  f" (A {m2.max_cred_ab[0]:.4f}, B {m2.max_cred_ab[1]:.4f})")
            lines.append(f"  credibility: {fmt_cells(m2.n_cred)} beyond tolerance, largest |B-A| "
                         f"{m2.max_cred:.6g} at {_xy(m2.max_cred_at_m)}{ab}")
    m3 = d.map3d
    if m3 is not None:
        lines.append(f"3D base map: {m3.n_differ} of {m3.n_compared} cells differ")
        if not d.equal:
            for f in m3.fields:
                vals = "" if f.at_m is None else f" (A {_num(f.a)}, B {_num(f.b)})"
                lines.append(f"  {f.name + ':':<12} {fmt_cells(f.n_cells)}, largest |B-A| "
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
