"""Merging 2D maps into coarser ones (paper III-B, last paragraph): 2 x 2 cells -> 1, repeated.

A merged cell covers the 2 x 2 cells ``(2i, 2j) .. (2i + 1, 2j + 1)`` of the finer level, in
unbounded cell indices, so levels of different maps (or tiles) line up: level-k cell ``g`` covers
level-0 cells ``[g * 2**k, (g + 1) * 2**k)``. Its elevation is the maximum of the defined heights
(NaN if none is defined) and its credibility the mean of the four, an undefined cell (NaN
elevation) counting as 0 -- a block with one surveyed cell is not as credible as a fully
surveyed one. Cells outside the input raster count as undefined.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Level", "merge2x2", "pyramid"]


@dataclass(frozen=True)
class Level:
    """One level of a map pyramid.

    Attributes
    ----------
    elevation_m : ndarray, shape (bx, by), float32
        Heights in metres (world z), NaN = undefined; indexed [x, y].
    credibility : ndarray, shape (bx, by), float32
        Credibility in [0, 1].
    gx0, gy0 : int
        Cell index (at this level) of element [0, 0].
    resolution_m : float
        Cell side at this level, metres.
    """

    elevation_m: npt.NDArray[np.float32]
    credibility: npt.NDArray[np.float32]
    gx0: int
    gy0: int
    resolution_m: float


def merge2x2(elevation_m: npt.ArrayLike, credibility: npt.ArrayLike, *, gx0: int = 0,
             gy0: int = 0, resolution_m: float = 1.0) -> Level:
    """Return the map with 2 x 2 blocks of cells merged into one cell of twice the size.

    Parameters
    ----------
    elevation_m : array_like, shape (bx, by), float
        Elevations in metres, NaN = undefined, indexed [x, y].
    credibility : array_like, shape (bx, by), float
        Credibilities in [0, 1].
    gx0, gy0 : int
        Cell index of element [0, 0]; blocks are aligned to even cell indices, so an odd origin
        pads one undefined row/column in front.
    resolution_m : float
        Cell side of the input, metres.

    Returns
    -------
    Level
        float32 layers of shape (ceil over the aligned blocks), origin ``(floor(gx0 / 2),
        floor(gy0 / 2))`` and resolution ``2 * resolution_m``.
    """
    elev = np.asarray(elevation_m, dtype=np.float64)
    cred = np.asarray(credibility, dtype=np.float64)
    if elev.ndim != 2 or cred.shape != elev.shape:
        raise ValueError(f"elevation_m and credibility must be 2D of one shape, got "
                         f"{elev.shape} and {cred.shape}")
    ox, oy = int(gx0) // 2, int(gy0) // 2
    px, py = int(gx0) - 2 * ox, int(gy0) - 2 * oy  # 0 or 1 padding cells in front
    bx, by = elev.shape
    mx, my = (px + bx + 1) // 2, (py + by + 1) // 2
    e = np.full((2 * mx, 2 * my), np.nan)
    c = np.zeros((2 * mx, 2 * my))
    e[px:px + bx, py:py + by] = elev
    c[px:px + bx, py:py + by] = cred
    defined = np.isfinite(e)
    c = np.where(defined, c, 0.0)
    e4 = np.where(defined, e, -np.inf).reshape(mx, 2, my, 2)
    top = e4.max(axis=(1, 3))
    out_e = np.where(np.isneginf(top), np.nan, top).astype(np.float32)
    out_c = (c.reshape(mx, 2, my, 2).sum(axis=(1, 3)) / 4.0).astype(np.float32)
    return Level(out_e, out_c, ox, oy, 2.0 * float(resolution_m))


def pyramid(elevation_m: npt.ArrayLike, credibility: npt.ArrayLike, *, levels: int | None = None,
            gx0: int = 0, gy0: int = 0, resolution_m: float = 1.0) -> list[Level]:
    """Return the pyramid of a 2D map: the map itself, then repeated 2 x 2 merges.

    Parameters
    ----------
    elevation_m, credibility, gx0, gy0, resolution_m
        As for :func:`merge2x2` (level 0).
    levels : int, optional
        Number of merges; by default merge until one cell is left (or, for a map straddling
        cell index 0, until the size stops shrinking: the blocks of cells -1 and 0 never meet).

    Returns
    -------
    list of Level
        ``levels + 1`` levels, finest first.
    """
    e = np.asarray(elevation_m, dtype=np.float32)
    c = np.asarray(credibility, dtype=np.float32)
    if e.ndim != 2 or c.shape != e.shape:
        raise ValueError(f"elevation_m and credibility must be 2D of one shape, got "
                         f"{e.shape} and {c.shape}")
    if levels is not None and levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    out = [Level(e.copy(), c.copy(), int(gx0), int(gy0), float(resolution_m))]
    while levels is None or len(out) <= levels:
        last = out[-1]
        if levels is None and (max(last.elevation_m.shape) <= 1
                               or min(last.elevation_m.shape) == 0):
            break
        nxt = merge2x2(last.elevation_m, last.credibility, gx0=last.gx0, gy0=last.gy0,
                       resolution_m=last.resolution_m)
        if levels is None and nxt.elevation_m.shape == last.elevation_m.shape:
            # Cells -1 and 0 never share a block (blocks align to even indices), so a map
            # straddling index 0 stops at 2 cells along that axis.
            break
        out.append(nxt)
    return out
