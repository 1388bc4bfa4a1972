"""Validation of the 2D map arguments every map writer takes (PNG, PLY)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt


def check_map2d(elevation_m: npt.ArrayLike, cred: npt.ArrayLike, origin_xy_m: Any,
                resolution_m: float, *, cred_dtype: Any = np.float64
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return elevation (float64), credibility (`cred_dtype`) and origin arrays after checking them.

    Parameters
    ----------
    elevation_m : array_like, shape (nx, ny)
        Elevation in metres indexed ``[ix, iy]``; NaN = undefined.
    cred : array_like, shape (nx, ny)
        Credibility of each cell.
    origin_xy_m : (float, float)
        World x, y in metres of the minimum corner of cell ``[0, 0]``.
    resolution_m : float
        Cell side in metres, > 0.

    Raises
    ------
    ValueError
        Naming the argument that is wrong.
    """
    elev = np.asarray(elevation_m, dtype=np.float64)
    cr = np.asarray(cred, dtype=cred_dtype)
    if elev.ndim != 2:
        raise ValueError(f"elevation_m must be a 2-D array indexed [ix, iy], got shape "
                         f"{elev.shape}")
    if cr.shape != elev.shape:
        raise ValueError(f"cred must have the shape of elevation_m {elev.shape}, got {cr.shape}")
    origin = np.asarray(origin_xy_m, dtype=np.float64)
    if origin.shape != (2,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin_xy_m must be two finite numbers (x, y) in metres, got "
                         f"{origin_xy_m!r}")
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution_m must be a positive number of metres, got {resolution_m!r}")
    return elev, cr, origin
