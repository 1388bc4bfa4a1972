"""Index arithmetic of the grids: world positions, unbounded cell indices, ring-buffer slots.

Three kinds of coordinates occur in the grid core, and an index (int) never shares a name with a
position (float metres):

* a **position** ``x_m`` in metres in the world frame ``odom`` (z up);
* a **cell index** ``g``: the unbounded integer ``floor(x_m / resolution_m)``; cell ``g`` covers
  ``[g * resolution_m, (g + 1) * resolution_m)``, its centre is ``(g + 0.5) * resolution_m``;
* a **storage index** ``s = g mod n`` of a ring buffer of ``n`` cells: the slot where cell ``g``
  lives while it is inside a window ``[origin, origin + n)``. Because the slot depends on ``g``
  alone, scrolling a window changes only its origin (grid_map's circular buffer, per axis).

Every function works on scalars and on arrays alike (numpy broadcasting). The ``*_nb`` variants are
the scalar forms the numba kernels inline; tests check that both agree.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)

__all__ = [
    "MAX_COORD_M",
    "cell_center_m",
    "cell_index",
    "cell_index_nb",
    "cell_lower_m",
    "in_window",
    "storage_index",
    "storage_index_nb",
    "storage_slices",
    "window_index",
    "window_origin_centered",
]


MAX_COORD_M = 1.0e9
"""Largest |coordinate| in metres the grids accept: far inside int64 cell indices even at 1 mm,
and far from the float overflow that would make the ray walk's arithmetic meaningless."""


def cell_index(x_m: npt.ArrayLike, resolution_m: float) -> npt.NDArray[np.int64]:
    """Return the unbounded cell index ``floor(x_m / resolution_m)`` of a position.

    Parameters
    ----------
    x_m : array_like of float
        Positions in metres along one axis of the world frame (any shape).
    resolution_m : float
        Cell size along that axis, metres, > 0.

    Returns
    -------
    ndarray of int64
        Cell indices, same shape as `x_m`.
    """
    return np.floor(np.asarray(x_m, dtype=np.float64) / resolution_m).astype(np.int64)


def cell_lower_m(index: npt.ArrayLike, resolution_m: float) -> npt.NDArray[np.float64]:
    """Return the lower boundary in metres of cells ``index`` (``index * resolution_m``)."""
    return np.asarray(index, dtype=np.int64).astype(np.float64) * resolution_m


def cell_center_m(index: npt.ArrayLike, resolution_m: float) -> npt.NDArray[np.float64]:
    """Return the centre in metres of cells ``index``: ``(index + 0.5) * resolution_m``."""
    return (np.asarray(index, dtype=np.int64).astype(np.float64) + 0.5) * resolution_m


def storage_index(index: npt.ArrayLike, size: int) -> npt.NDArray[np.int64]:
    """Return the ring-buffer slot ``index mod size`` (always in ``[0, size)``) of cell indices."""
    return np.mod(np.asarray(index, dtype=np.int64), np.int64(size))


def storage_slices(first: int, stop: int, size: int) -> list[slice]:
    """Return the (at most two) slices of ring slots that hold the cells ``[first, stop)``.

    ``stop - first`` must be in ``[0, size]``; the slots of consecutive cells are consecutive
    except where they wrap from ``size - 1`` to 0.
    """
    n = stop - first
    if not 0 <= n <= size:
        raise ValueError(f"cell range [{first}, {stop}) does not fit a ring of {size} slots")
    if n == 0:
        return []
    s0 = int(first) % size
    if s0 + n <= size:
        return [slice(s0, s0 + n)]
    return [slice(s0, size), slice(0, s0 + n - size)]


def in_window(index: npt.ArrayLike, origin: int, size: int) -> npt.NDArray[np.bool_]:
    """Return whether cell indices lie in the window ``[origin, origin + size)``."""
    g = np.asarray(index, dtype=np.int64)
    return (g >= origin) & (g < origin + size)


def window_index(index: npt.ArrayLike, origin: int) -> npt.NDArray[np.int64]:
    """Return the position ``g - origin`` of cell indices inside a window starting at `origin`."""
    return np.asarray(index, dtype=np.int64) - np.int64(origin)


def window_origin_centered(center_index: int, size: int) -> int:
    """Return the origin of a window of ``size`` cells that puts ``center_index`` at its centre.

    The centre cell sits at window position ``size // 2`` (for an even size, the upper one of the
    two middle cells), so the window is ``[center - size // 2, center - size // 2 + size)``.
    """
    return int(center_index) - int(size) // 2


@numba.njit(cache=True, inline="always")
def cell_index_nb(x_m: float, resolution_m: float) -> int:
    """Return ``floor(x_m / resolution_m)`` as an int (scalar form for numba kernels)."""
    return int(math.floor(x_m / resolution_m))


@numba.njit(cache=True, inline="always")
def storage_index_nb(index: int, size: int) -> int:
    """Return ``index mod size`` in ``[0, size)`` (scalar form for numba kernels)."""
    s = index % size
    # numba follows Python's sign rule for %, but keep the guard: a negative slot would
    # silently index from the end of an array.
    if s < 0:
        s += size
    return s
