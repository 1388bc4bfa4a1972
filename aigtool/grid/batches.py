"""Measurement batches, validated once, in the arrays every cell-update model reads.

One **batch** is one sensor message (docs/grid.md, "Measurement batches"): either the rays of
one sensor kind at one time with one motion value, every ray ending in a hit, or one foot
contact (obs = 1 at the sole cell, obs = 0 for the cells the foot fills directly above it).
:class:`Batches` holds a sequence of B batches in order as flat arrays; its constructors check
everything a kernel relies on, so a model's :meth:`~aigtool.grid.model.CellModel.integrate`
needs no checks of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from aigtool.grid.cells import N_SENSOR_KINDS, SENSOR_FOOT
from aigtool.grid.index import MAX_COORD_M

__all__ = ["BatchStats", "Batches"]


@dataclass(frozen=True)
class BatchStats:
    """What one batch did to the base map.

    Attributes
    ----------
    cells_updated : int
        Distinct cells that received an observation (``hits + free``).
    hits : int
        Distinct cells updated with obs = 1.
    free : int
        Distinct cells updated with obs = 0.
    rays_clipped : int
        Rays (or foot contacts) with any part outside the window; a ray entirely outside
        updates nothing, a hit outside the window gives no hit.
    """

    cells_updated: int
    hits: int
    free: int
    rays_clipped: int


def _check_common(kind: int, t_ns: int, motion: float) -> tuple[int, int, float]:
    if isinstance(kind, bool) or not isinstance(kind, (int, np.integer)):
        raise TypeError(f"kind must be an int sensor kind, got {type(kind).__name__}")
    if not 0 <= int(kind) < N_SENSOR_KINDS:
        raise ValueError(f"kind must be in [0, {N_SENSOR_KINDS}), got {kind}")
    if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
        raise TypeError(f"t_ns must be an int (nanoseconds), got {type(t_ns).__name__}")
    motion_f = float(motion)
    if not 0.0 <= motion_f <= 1.0:
        raise ValueError(f"motion must be in [0, 1] (speed / max speed), got {motion!r}")
    return int(kind), int(t_ns), motion_f


def _within(a: npt.NDArray[np.float64]) -> bool:
    """Return whether every value of `a` is finite and within +-MAX_COORD_M (False on NaN)."""
    return bool(a.max() <= MAX_COORD_M and a.min() >= -MAX_COORD_M)


def _within3(a: npt.NDArray[np.float64]) -> bool:
    """Return :func:`_within` of the 3 values of `a`, in Python (no numpy reductions)."""
    return all(-MAX_COORD_M <= v <= MAX_COORD_M for v in a.tolist())


@dataclass(frozen=True, eq=False)
class Batches:
    """A sequence of B measurement batches, in order, as validated contiguous arrays.

    Build it with :meth:`of` (many batches), :meth:`rays` or :meth:`foot` (one batch); the
    constructors check shapes, ranges and finiteness. Batch ``i`` is a foot contact when
    ``is_foot[i]``, otherwise the rays ``origins_m[ray_start[i]:ray_stop[i]]`` to
    ``ends_m[...]``.

    Attributes
    ----------
    is_foot : ndarray of bool, shape (B,)
    ray_start, ray_stop : ndarray of int64, shape (B,)
        Row range of a ray batch's rays (ignored for foot contacts).
    origins_m, ends_m : ndarray of float64, shape (R, 3)
        All rays of all ray batches, world frame ``odom``, metres; every ray ends in a hit.
    soles_m : ndarray of float64, shape (B, 3)
        Sole position of each foot contact (ignored for ray batches).
    foot_height_m : ndarray of float64, shape (B,)
        Height of the foot above its sole (ignored for ray batches).
    kinds : ndarray of int64, shape (B,)
        Sensor kind of each batch (``SENSOR_*``).
    t_ns : ndarray of int64, shape (B,)
        Time of each batch, nanoseconds.
    motion : ndarray of float64, shape (B,)
        Motion status in [0, 1]: body speed / maximum speed, 0 = at rest.

    Examples
    --------
    >>> b = Batches.rays([[0.0, 0.0, 0.2]], [[0.1, 0.0, -0.05]], kind=0, t_ns=10, motion=0.0)
    >>> len(b), b.is_foot.tolist(), b.ray_stop.tolist()
    (1, [False], [1])
    """

    is_foot: npt.NDArray[np.bool_]
    ray_start: npt.NDArray[np.int64]
    ray_stop: npt.NDArray[np.int64]
    origins_m: npt.NDArray[np.float64]
    ends_m: npt.NDArray[np.float64]
    soles_m: npt.NDArray[np.float64]
    foot_height_m: npt.NDArray[np.float64]
    kinds: npt.NDArray[np.int64]
    t_ns: npt.NDArray[np.int64]
    motion: npt.NDArray[np.float64]

    def __len__(self) -> int:
        """Return the number of batches B."""
        return int(self.is_foot.shape[0])

    @classmethod
    def of(cls, *, is_foot: npt.ArrayLike, ray_start: npt.ArrayLike, ray_stop: npt.ArrayLike,
           origins_m: npt.ArrayLike, ends_m: npt.ArrayLike, soles_m: npt.ArrayLike,
           foot_height_m: npt.ArrayLike, kinds: npt.ArrayLike, t_ns: npt.ArrayLike,
           motion: npt.ArrayLike) -> Batches:
        """Return the checked batch sequence of the given arrays (see the class attributes).

        Raises
        ------
        ValueError
            On arrays of the wrong shape, ray ranges that do not index the rays, kinds or
            motion out of range, or coordinates that are not finite or beyond
            ``index.MAX_COORD_M``.
        """
        foot = np.ascontiguousarray(is_foot, dtype=np.bool_)
        b = foot.shape[0]
        start = np.ascontiguousarray(ray_start, dtype=np.int64)
        stop = np.ascontiguousarray(ray_stop, dtype=np.int64)
        origins = np.ascontiguousarray(origins_m, dtype=np.float64).reshape(-1, 3)
        ends = np.ascontiguousarray(ends_m, dtype=np.float64).reshape(-1, 3)
        soles = np.ascontiguousarray(soles_m, dtype=np.float64).reshape(-1, 3)
        heights = np.ascontiguousarray(foot_height_m, dtype=np.float64)
        kind_a = np.ascontiguousarray(kinds, dtype=np.int64)
        t_a = np.ascontiguousarray(t_ns, dtype=np.int64)
        motion_a = np.ascontiguousarray(motion, dtype=np.float64)
        for name, arr in (("ray_start", start), ("ray_stop", stop), ("foot_height_m", heights),
                          ("kinds", kind_a), ("t_ns", t_a), ("motion", motion_a)):
            if arr.shape != (b,):
                raise ValueError(f"{name} must have shape ({b},) like is_foot, got {arr.shape}")
        if soles.shape != (b, 3):
            raise ValueError(f"soles_m must have shape ({b}, 3), got {soles.shape}")
        if origins.shape != ends.shape:
            raise ValueError(f"origins_m and ends_m differ in shape: {origins.shape}, "
                             f"{ends.shape}")
        rays = ~foot
        if rays.any() and (start[rays].min() < 0 or stop[rays].max() > len(origins)
                           or (stop[rays] < start[rays]).any()):
            raise ValueError("ray_start/ray_stop must index origins_m")
        if b and (kind_a.min() < 0 or kind_a.max() >= N_SENSOR_KINDS):
            raise ValueError(f"kinds must be in [0, {N_SENSOR_KINDS})")
        if b and not ((motion_a >= 0.0).all() and (motion_a <= 1.0).all()):
            raise ValueError("motion must be in [0, 1] (speed / max speed)")
        if not (np.isfinite(origins).all() and np.isfinite(ends).all()
                and np.isfinite(soles[foot]).all() and np.isfinite(heights[foot]).all()
                and (heights[foot] >= 0).all()):
            raise ValueError("ray ends, soles and foot heights must be finite (heights >= 0)")
        for arr in (origins, ends, soles[foot]):
            if arr.size and np.abs(arr).max() > MAX_COORD_M:
                raise ValueError(f"ray ends and soles must lie within +-{MAX_COORD_M:g} m")
        return cls(foot, start, stop, origins, ends, soles, heights, kind_a, t_a, motion_a)

    @classmethod
    def rays(cls, origins_m: npt.ArrayLike, ends_m: npt.ArrayLike, *, kind: int, t_ns: int,
             motion: float) -> Batches:
        """Return the one-batch sequence of hit rays of one sensor kind at one time.

        Parameters
        ----------
        origins_m, ends_m : array_like, shape (N, 3), float
            Sensor origin and hit point of each ray, metres, world frame ``odom``; one origin
            of shape (3,) is shared by all rays. Every ray ends in a hit (drop out-of-range
            readings before).
        kind : int
            Sensor kind of the whole batch (``SENSOR_*``).
        t_ns : int
            Time of the batch, int64 nanoseconds.
        motion : float
            Motion status in [0, 1]: body speed / maximum speed, 0 = at rest.

        Raises
        ------
        ValueError, TypeError
            On arrays of the wrong shape, non-finite coordinates or out-of-range arguments.
        """
        kind_i, t_i, motion_f = _check_common(kind, t_ns, motion)
        origins = np.ascontiguousarray(origins_m, dtype=np.float64)
        ends = np.ascontiguousarray(ends_m, dtype=np.float64)
        shared = origins.ndim == 1 and origins.shape == (3,) and ends.ndim == 2
        if shared:
            one = origins
            origins = np.empty(ends.shape, dtype=np.float64)
            if ends.shape[1] == 3:  # one column at a time: about 2.5x faster than broadcasting
                origins[:, 0], origins[:, 1], origins[:, 2] = one[0], one[1], one[2]
            else:
                origins[...] = one
        if origins.ndim != 2 or origins.shape[1:] != (3,) or ends.shape != origins.shape:
            raise ValueError(f"origins_m and ends_m must both have shape (N, 3), got "
                             f"{origins.shape} and {ends.shape}")
        # Few passes on the common path: the maximum and minimum are NaN when any x is NaN, so
        # the comparisons fail for NaN, infinities and coordinates beyond the limit alike; only
        # then is the cause looked for. A shared origin is checked once, not per ray. (This
        # constructor is the per-scan cost of a small batch.)
        if origins.size and not ((_within3(one) if shared else _within(origins))
                                 and _within(ends)):
            if not (np.isfinite(origins).all() and np.isfinite(ends).all()):
                raise ValueError("origins_m and ends_m must be finite")
            raise ValueError(f"origins_m and ends_m must lie within +-{MAX_COORD_M:g} m")
        # Already checked: the arrays of one batch, as `of` would return them.
        return cls(np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.int64),
                   np.array([len(ends)], dtype=np.int64), origins, ends,
                   np.zeros((1, 3), dtype=np.float64), np.zeros(1, dtype=np.float64),
                   np.array([kind_i], dtype=np.int64), np.array([t_i], dtype=np.int64),
                   np.array([motion_f], dtype=np.float64))

    @classmethod
    def foot(cls, sole_m: npt.ArrayLike, foot_height_m: float, *, t_ns: int, motion: float,
             kind: int = SENSOR_FOOT) -> Batches:
        """Return the one-batch sequence of one foot contact.

        The cell holding the sole gets obs = 1; the cells directly above it whose lower
        boundary lies below ``sole_z + foot_height_m`` (cell indices ``gz_sole + 1 ..
        floor((sole_z + foot_height_m) / res_z)``) get obs = 0, since the foot fills them.

        Parameters
        ----------
        sole_m : array_like, shape (3,)
            Sole position of the foot in stance, metres, world frame ``odom``.
        foot_height_m : float
            Height of the foot above its sole, metres (``sensors.foot.foot_height_m``), >= 0.
        t_ns, motion, kind
            As in :meth:`rays`; `kind` defaults to the foot sensor.
        """
        kind_i, t_i, motion_f = _check_common(kind, t_ns, motion)
        sole = np.ascontiguousarray(sole_m, dtype=np.float64)
        if sole.shape != (3,) or not np.isfinite(sole).all() or np.abs(sole).max() > MAX_COORD_M:
            raise ValueError(f"sole_m must be 3 finite coordinates within +-{MAX_COORD_M:g} m, "
                             f"got {sole_m!r}")
        h = float(foot_height_m)
        if not (math.isfinite(h) and 0.0 <= h <= MAX_COORD_M):
            raise ValueError(f"foot_height_m must be finite and >= 0, got {foot_height_m!r}")
        return cls.of(is_foot=[True], ray_start=[0], ray_stop=[0], origins_m=np.zeros((0, 3)),
                      ends_m=np.zeros((0, 3)), soles_m=sole.reshape(1, 3), foot_height_m=[h],
                      kinds=[kind_i], t_ns=[t_i], motion=[motion_f])
