"""Simulated terrains: heightfields with exact, vectorised height and ray queries.

A terrain is the union of solids, each a column under a top surface: the ground (a plane or a
smooth sum of sine waves), boxes (step levels, walls), vertical cylinders (stumps) and
ellipsoids on cylinders (bushes). Its height at (x, y) is the maximum of the tops there; a ray
hits it where it first enters any of the solids. The convex solids (plane, box, cylinder,
ellipsoid) are intersected in closed form; the smooth ground by conservative marching (the
step never passes the first root, thanks to a bound on the surface slope) finished by
bisection.

The layouts are fixed: `--seed` changes the sensor noise, never the terrain, so a survey and
the maps built from different runs can be compared. All coordinates are world frame `odom`,
metres, z up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from aigtool.sim.names import TERRAIN_NAMES

F64 = NDArray[np.float64]

__all__ = ["TERRAIN_NAMES", "Box", "Cylinder", "Ellipsoid", "Plane", "SineGround", "Terrain",
           "make_terrain"]

_INF = math.inf


_MANY_BOXES = 16
"""A terrain with this many boxes or more evaluates their heights all at once."""
_PARALLEL_REACH_M = 1000.0
"""No ray of a terrain is followed further than this (the laser's range is 5 m)."""


def _interval_box(o: F64, d: F64, lo: tuple[float, ...], hi: tuple[float, ...]
                  ) -> tuple[F64, F64]:
    """Return the ray parameter interval [t0, t1] inside an axis-aligned slab box."""
    t0 = np.full(o.shape[0], -_INF)
    t1 = np.full(o.shape[0], _INF)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for axis in range(len(lo)):
            oa, da = o[:, axis], d[:, axis]
            a = (lo[axis] - oa) / da
            b = (hi[axis] - oa) / da
            near = np.minimum(a, b)
            far = np.maximum(a, b)
            # A ray parallel to the slab is inside it for every t or for none. "Parallel"
            # includes a component too small to move the coordinate by half an ulp within
            # _PARALLEL_REACH_M: in floating point such a ray stays on its coordinate, and the
            # heights along it must agree with the slab's verdict.
            par = (da == 0.0) | (np.abs(da) * _PARALLEL_REACH_M < 0.5 * np.spacing(np.abs(oa)))
            inside = (oa >= lo[axis]) & (oa <= hi[axis])
            near = np.where(par, np.where(inside, -_INF, _INF), near)
            far = np.where(par, np.where(inside, _INF, -_INF), far)
            t0 = np.maximum(t0, near)
            t1 = np.minimum(t1, far)
    return t0, t1


def _first_entry(t0: F64, t1: F64) -> F64:
    """Return the first t >= 0 inside [t0, t1] (0 if the origin is inside), inf if none."""
    hit = (t1 >= np.maximum(t0, 0.0)) & (t1 >= 0.0)
    return np.where(hit, np.maximum(t0, 0.0), _INF)


def _quadratic_interval(a: F64, b: F64, c: F64) -> tuple[F64, F64]:
    """Return the interval where a t^2 + b t + c <= 0 (a > 0); empty as (inf, -inf)."""
    disc = b * b - 4 * a * c
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    # The numerically stable pair of roots.
    q = -0.5 * (b + np.copysign(sq, b))
    # c / q of a tiny q overflows to the infinite root it stands for.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r1 = q / a
        r2 = np.where(q != 0.0, c / q, r1)
    lo = np.minimum(r1, r2)
    hi = np.maximum(r1, r2)
    return np.where(ok, lo, _INF), np.where(ok, hi, -_INF)


@dataclass(frozen=True)
class Plane:
    """The half-space under the plane z = z0 + gx * x + gy * y (the ground of flat, slope)."""

    z0_m: float = 0.0
    gx: float = 0.0
    gy: float = 0.0

    def height(self, x: F64, y: F64) -> F64:
        """Return the plane's height at (x, y), metres."""
        return self.z0_m + self.gx * x + self.gy * y

    def entry(self, o: F64, d: F64) -> F64:
        """Return the distance along unit rays (N, 3) to the half-space (inf if never)."""
        # f(t) = o_z + t d_z - height(o + t d) <= 0
        f0 = o[:, 2] - self.height(o[:, 0], o[:, 1])
        df = d[:, 2] - self.gx * d[:, 0] - self.gy * d[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -f0 / df
        return np.where(f0 <= 0.0, 0.0, np.where(df < 0.0, t, _INF))


@dataclass(frozen=True)
class Box:
    """The column [x0, x1] x [y0, y1] x (-inf, top]: a step level, an obstacle or a wall."""

    x0_m: float
    x1_m: float
    y0_m: float
    y1_m: float
    top_m: float

    def height(self, x: F64, y: F64) -> F64:
        """Return the box top inside its footprint, -inf outside."""
        inside = (x >= self.x0_m) & (x <= self.x1_m) & (y >= self.y0_m) & (y <= self.y1_m)
        return np.where(inside, self.top_m, -_INF)

    def entry(self, o: F64, d: F64) -> F64:
        """Return the distance along unit rays (N, 3) to the box (inf if missed)."""
        t0, t1 = _interval_box(o, d, (self.x0_m, self.y0_m, -_INF),
                               (self.x1_m, self.y1_m, self.top_m))
        return _first_entry(t0, t1)


@dataclass(frozen=True)
class Cylinder:
    """The vertical column of radius r about (cx, cy) up to `top_m`: a stump."""

    cx_m: float
    cy_m: float
    radius_m: float
    top_m: float

    def height(self, x: F64, y: F64) -> F64:
        """Return the cylinder top inside its disc, -inf outside."""
        inside = (x - self.cx_m) ** 2 + (y - self.cy_m) ** 2 <= self.radius_m ** 2
        return np.where(inside, self.top_m, -_INF)

    def entry(self, o: F64, d: F64) -> F64:
        """Return the distance along unit rays (N, 3) to the column (inf if missed)."""
        ox, oy = o[:, 0] - self.cx_m, o[:, 1] - self.cy_m
        dx, dy = d[:, 0], d[:, 1]
        a = dx * dx + dy * dy
        vertical = a < 1e-300
        a_s = np.where(vertical, 1.0, a)
        t0, t1 = _quadratic_interval(a_s, 2 * (ox * dx + oy * dy),
                                     ox * ox + oy * oy - self.radius_m ** 2)
        # A vertical ray is inside the disc for all t or for none.
        in_disc = ox * ox + oy * oy <= self.radius_m ** 2
        t0 = np.where(vertical, np.where(in_disc, -_INF, _INF), t0)
        t1 = np.where(vertical, np.where(in_disc, _INF, -_INF), t1)
        z0, z1 = _interval_box(o[:, 2:3], d[:, 2:3], (-_INF,), (self.top_m,))
        return _first_entry(np.maximum(t0, z0), np.minimum(t1, z1))


@dataclass(frozen=True)
class Ellipsoid:
    """The ellipsoid with centre (cx, cy, base), horizontal radius r, half height h: a bush.

    Pair it with a :class:`Cylinder` of the same disc up to `base_m` so that the solid is a
    column under the cap.
    """

    cx_m: float
    cy_m: float
    base_m: float
    radius_m: float
    half_height_m: float

    def height(self, x: F64, y: F64) -> F64:
        """Return the cap's top inside its disc, -inf outside."""
        rho2 = ((x - self.cx_m) ** 2 + (y - self.cy_m) ** 2) / self.radius_m ** 2
        top = self.base_m + self.half_height_m * np.sqrt(np.maximum(1.0 - rho2, 0.0))
        return np.where(rho2 <= 1.0, top, -_INF)

    def entry(self, o: F64, d: F64) -> F64:
        """Return the distance along unit rays (N, 3) to the ellipsoid (inf if missed)."""
        s = np.array([1 / self.radius_m, 1 / self.radius_m, 1 / self.half_height_m])
        oc = (o - np.array([self.cx_m, self.cy_m, self.base_m])) * s
        ds = d * s
        t0, t1 = _quadratic_interval(np.sum(ds * ds, 1), 2 * np.sum(oc * ds, 1),
                                     np.sum(oc * oc, 1) - 1.0)
        return _first_entry(t0, t1)


@dataclass(frozen=True)
class SineGround:
    """Uneven ground z = z0 + sum_k a_k sin(kx_k x + ky_k y + phase_k) (outdoor)."""

    z0_m: float
    amplitude_m: tuple[float, ...]
    kx_rad_per_m: tuple[float, ...]
    ky_rad_per_m: tuple[float, ...]
    phase_rad: tuple[float, ...]
    slope_bound: float = field(init=False)

    def __post_init__(self) -> None:
        # |grad z| <= sum |a_k| |k_k|: the Lipschitz bound that keeps the marching safe.
        bound = sum(abs(a) * math.hypot(kx, ky) for a, kx, ky in
                    zip(self.amplitude_m, self.kx_rad_per_m, self.ky_rad_per_m, strict=True))
        object.__setattr__(self, "slope_bound", bound)

    def height(self, x: F64, y: F64) -> F64:
        """Return the ground height at (x, y), metres."""
        z = np.full(np.broadcast(x, y).shape, self.z0_m)
        for a, kx, ky, ph in zip(self.amplitude_m, self.kx_rad_per_m, self.ky_rad_per_m,
                                 self.phase_rad, strict=True):
            z = z + a * np.sin(kx * x + ky * y + ph)
        return z

    def entry(self, o: F64, d: F64, max_range_m: float = 50.0) -> F64:
        """Return the distance along unit rays (N, 3) to the ground (inf beyond max_range_m).

        Sphere-tracing in the vertical: f(t) = ray z - ground z falls by at most
        K = |d_z| + slope_bound * |d_xy| per metre, so a step of f/K never passes the first
        root. Once f < 1e-7 m the root is bracketed and refined by bisection to 1e-12 m; a
        grazing ray that cannot be bracketed keeps the marched t (f < 1e-7 m).
        """
        def f(idx: NDArray[np.int64], t: F64) -> F64:
            p = o[idx] + t[:, None] * d[idx]
            return p[:, 2] - self.height(p[:, 0], p[:, 1])

        n = o.shape[0]
        k = np.abs(d[:, 2]) + self.slope_bound * np.hypot(d[:, 0], d[:, 1]) + 1e-12
        t = np.zeros(n)
        every = np.arange(n)
        ft = f(every, t)
        out = np.where(ft <= 0.0, 0.0, _INF)
        idx = every[ft > 1e-7]
        t_i, f_i = t[idx], ft[idx]
        done_idx: list[NDArray[np.int64]] = [every[(ft > 0.0) & (ft <= 1e-7)]]
        done_t: list[F64] = [t[done_idx[0]]]
        for _ in range(2000):
            if idx.size == 0:
                break
            t_i = t_i + f_i / k[idx]
            f_i = f(idx, t_i)
            near = f_i <= 1e-7
            if np.any(near):
                done_idx.append(idx[near])
                done_t.append(t_i[near])
            keep = ~near & (t_i < max_range_m)
            idx, t_i, f_i = idx[keep], t_i[keep], f_i[keep]
        hit = np.concatenate(done_idx)
        lo = np.concatenate(done_t)
        # A point past the root: f falls at rate >= |f'| there; step far enough to cross.
        hi = lo + 1e-5
        f_hi = f(hit, hi)
        bis = f_hi <= 0.0
        for _ in range(24):  # 1e-5 m / 2^24 < 1e-12 m
            mid = 0.5 * (lo + hi)
            above = f(hit, mid) > 0.0
            lo = np.where(bis & above, mid, lo)
            hi = np.where(bis & ~above, mid, hi)
        out[hit] = np.where(bis, hi, lo)
        return out


Solid = Plane | Box | Cylinder | Ellipsoid | SineGround


@dataclass(frozen=True)
class Terrain:
    """A named terrain: its solids, the path the robot walks and the area to survey.

    Attributes
    ----------
    name : str
    solids : tuple
        The union of these is the ground.
    path_xy_m : ndarray, shape (K, 2)
        Waypoints of the body's path in odom (densely sampled, piecewise linear).
    survey_bounds_m : (x0, x1, y0, y1)
        The area a surveyor measures (the walked area with a margin).
    open_ended : bool
        True if the path can be extended straight ahead as far as needed (flat, slope).
    """

    name: str
    solids: tuple[Solid, ...]
    path_xy_m: F64
    survey_bounds_m: tuple[float, float, float, float]
    open_ended: bool = False

    @cached_property
    def _box_table(self) -> F64 | None:
        """Return the boxes as rows (x0, x1, y0, y1, top) when there are many, else None."""
        boxes = [s for s in self.solids if isinstance(s, Box)]
        if len(boxes) < _MANY_BOXES:
            return None
        return np.array([[b.x0_m, b.x1_m, b.y0_m, b.y1_m, b.top_m] for b in boxes])

    def height(self, x: ArrayLike, y: ArrayLike) -> F64:
        """Return the terrain height (metres, odom) at points (x, y) of any common shape."""
        xa = np.asarray(x, dtype=np.float64)
        ya = np.asarray(y, dtype=np.float64)
        shape = np.broadcast(xa, ya).shape
        z = np.full(shape, -_INF)
        table = self._box_table if int(np.prod(shape)) <= 2048 else None
        for s in self.solids:
            if table is None or not isinstance(s, Box):
                z = np.maximum(z, s.height(xa, ya))
        if table is not None:
            # Many boxes (the stepping blocks) and few points (the closed loop's foot
            # queries): all boxes at once, in slices of points -- the same values as one box
            # at a time (a maximum of the same tops); for many points the loop is faster.
            px = np.broadcast_to(xa, shape).ravel()
            py = np.broadcast_to(ya, shape).ravel()
            flat = z.ravel()
            for lo in range(0, px.shape[0], 4096):
                qx, qy = px[lo:lo + 4096, None], py[lo:lo + 4096, None]
                inside = ((qx >= table[:, 0]) & (qx <= table[:, 1]) & (qy >= table[:, 2])
                          & (qy <= table[:, 3]))
                tops = np.where(inside, table[:, 4], -_INF).max(axis=1)
                flat[lo:lo + 4096] = np.maximum(flat[lo:lo + 4096], tops)
            z = flat.reshape(shape)
        return z

    def raycast(self, origins_m: ArrayLike, dirs: ArrayLike, max_range_m: float = 50.0) -> F64:
        """Return the distance along each ray to its first hit on the terrain.

        Parameters
        ----------
        origins_m : array_like, shape (N, 3)
            Ray origins in odom, metres.
        dirs : array_like, shape (N, 3)
            Unit directions in odom.
        max_range_m : float
            Hits further away are reported as inf.

        Returns
        -------
        ndarray, shape (N,), float64
            Metres; 0 for an origin inside the ground; inf for no hit within `max_range_m`.
        """
        o = np.atleast_2d(np.asarray(origins_m, dtype=np.float64))
        d = np.atleast_2d(np.asarray(dirs, dtype=np.float64))
        best = np.full(o.shape[0], _INF)
        for s in self.solids:
            t = s.entry(o, d, max_range_m) if isinstance(s, SineGround) else s.entry(o, d)
            best = np.minimum(best, t)
        return np.where(best <= max_range_m, best, _INF)

    def extended_path(self, length_m: float) -> F64:
        """Return the path waypoints, extended straight on to at least `length_m` if open."""
        pts = self.path_xy_m
        have = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
        if not self.open_ended or have >= length_m:
            return pts
        heading = pts[-1] - pts[-2]
        heading = heading / np.hypot(*heading)
        return np.vstack([pts, pts[-1] + heading * (length_m - have + 1.0)])


def _line(x0: float, x1: float, y: float = 0.0) -> F64:
    return np.array([[x0, y], [x1, y]])


def _flat() -> Terrain:
    return Terrain("flat", (Plane(0.0),), _line(0.0, 10.0), (-0.6, 10.6, -1.0, 1.0),
                   open_ended=True)


def _slope() -> Terrain:
    # Flat for the first 1.5 m, then up a 10 % ramp (5.7 degrees): the union of the floor
    # and the inclined half-space.
    g = 0.10
    return Terrain("slope", (Plane(0.0), Plane(-g * 1.5, g, 0.0)), _line(0.0, 10.0),
                   (-0.6, 10.6, -1.0, 1.0), open_ended=True)


PARCOURS_STEPS: tuple[tuple[float, float, float], ...] = (
    (2.0, 3.0, 0.08),   # up 8 cm
    (3.0, 4.2, 0.15),   # up 7 cm more
    (4.2, 5.0, 0.05),   # down 10 cm
)
"""The full-width step levels of the parcours: (x start, x end, top height), metres."""


def _parcours() -> Terrain:
    # The indoor course of the paper's Fig. 4 / Fig. 6: a floor, three step levels the path
    # crosses full width (up 8, up 7, down 10, down 5 cm), an obstacle under the right legs
    # only (paper IV: "with its right legs climbing across the obstacle"), and a dead end of
    # walls. The robot walks 6.5 m along +x: about two minutes at 0.06 m/s.
    half_w = 1.0
    solids: list[Solid] = [Plane(0.0)]
    for x0, x1, top in PARCOURS_STEPS:
        solids.append(Box(x0, x1, -half_w, half_w, top))
    solids.append(Box(5.6, 6.3, -0.60, -0.18, 0.12))        # right-side obstacle, 12 cm
    solids.append(Box(7.8, 8.0, -half_w, half_w, 0.50))      # front wall of the dead end
    solids.append(Box(6.0, 8.0, 0.80, 0.90, 0.50))           # left wall
    solids.append(Box(6.0, 8.0, -0.90, -0.80, 0.50))         # right wall
    return Terrain("parcours", tuple(solids), _line(0.5, 7.0), (-0.2, 8.0, -1.0, 1.0))


def _outdoor() -> Terrain:
    # Uneven ground (a few centimetres over metres), stumps and small bushes (paper IV,
    # Fig. 5). The layout comes from a fixed generator so every run sees the same terrain.
    rng = np.random.default_rng(20080519)
    n = 5
    amp = tuple(float(a) for a in rng.uniform(0.008, 0.018, n))
    wavelength = rng.uniform(0.8, 3.0, n)
    ang = rng.uniform(0.0, math.pi, n)
    kx = tuple(float(2 * math.pi / w * math.cos(a)) for w, a in zip(wavelength, ang, strict=True))
    ky = tuple(float(2 * math.pi / w * math.sin(a)) for w, a in zip(wavelength, ang, strict=True))
    ph = tuple(float(p) for p in rng.uniform(0.0, 2 * math.pi, n))
    ground = SineGround(0.0, amp, kx, ky, ph)
    solids: list[Solid] = [ground]
    # The path: 3.8 m along a gentle S curve (radius >= 3 m).
    xs = np.linspace(0.0, 3.8, 381)
    path = np.stack([xs, 0.25 * np.sin(2 * math.pi * xs / 6.0)], -1)

    def ground_at(x: float, y: float) -> float:
        return float(ground.height(np.array(x), np.array(y)))

    def lateral(x: float) -> float:
        return 0.25 * math.sin(2 * math.pi * x / 6.0)

    # Stumps: (x along the path, offset to the left of it, radius, height above the ground).
    stumps = [(1.0, -0.38, 0.08, 0.07), (1.9, 0.36, 0.10, 0.10), (2.7, -0.34, 0.07, 0.06),
              (3.3, 0.75, 0.12, 0.15), (0.6, 0.80, 0.09, 0.12), (2.3, -0.85, 0.11, 0.14)]
    for x, off, r, h in stumps:
        y = lateral(x) + off
        solids.append(Cylinder(x, y, r, ground_at(x, y) + h))
    # Bushes: low ones beside the foot tracks and under them, taller ones off the path.
    bushes = [(1.4, 0.40, 0.16, 0.08), (2.2, -0.42, 0.18, 0.09), (3.0, 0.30, 0.15, 0.07),
              (1.2, -0.95, 0.30, 0.25), (2.9, -0.90, 0.25, 0.22), (0.3, -0.60, 0.20, 0.15)]
    for x, off, r, h in bushes:
        y = lateral(x) + off
        base = ground_at(x, y) - 0.01
        solids.append(Cylinder(x, y, r, base))
        solids.append(Ellipsoid(x, y, base, r, h + 0.01))
    return Terrain("outdoor", tuple(solids), path, (-0.6, 4.6, -1.4, 1.4))


STAIRS_RISERS_M: tuple[float, ...] = (0.06, 0.10, 0.08, -0.12, -0.06, -0.06, 0.12, 0.08,
                                      -0.10, -0.10, 0.06, 0.06, 0.10, -0.06, -0.08, -0.08,
                                      0.08, 0.12, -0.12, -0.08)
"""The stairs' risers in walking order (metres; up positive): flights of 6-12 cm up and down."""
STAIRS_TREAD_M = 0.24
"""Depth of every tread of the stairs (two 12 cm steps of a foot)."""


def _stairs() -> Terrain:
    # Flights of 6-12 cm up and down, 24 cm treads, full width, after a 1.5 m floor: every
    # second step of a foot changes level. The levels never leave 0-0.30 m.
    half_w = 1.0
    solids: list[Solid] = [Plane(0.0)]
    x, z = 1.5, 0.0
    for rise in STAIRS_RISERS_M:
        z = round(z + rise, 6)
        if z > 0.0:
            solids.append(Box(x, x + STAIRS_TREAD_M, -half_w, half_w, z))
        x += STAIRS_TREAD_M
    return Terrain("stairs", tuple(solids), _line(0.5, x + 1.0), (-0.2, x + 2.0, -1.0, 1.0))


BLOCKS_AREA_M = (1.4, 6.2, -0.70, 0.70)
"""x0, x1, y0, y1 of the stepping-block field."""
BLOCK_SIDE_M, BLOCK_GAP_M = 0.16, 0.04


def _blocks() -> Terrain:
    # Square stepping blocks of 16 cm with 4 cm gaps between them (the floor shows in the
    # gaps), each 4-15 cm high, from a fixed generator: most steps change level.
    rng = np.random.default_rng(20260117)
    x0, x1, y0, y1 = BLOCKS_AREA_M
    pitch = BLOCK_SIDE_M + BLOCK_GAP_M
    nx, ny = int(round((x1 - x0) / pitch)), int(round((y1 - y0) / pitch))
    tops = np.round(rng.uniform(0.04, 0.15, (nx, ny)), 3)
    solids: list[Solid] = [Plane(0.0)]
    for i in range(nx):
        for j in range(ny):
            bx, by = x0 + i * pitch, y0 + j * pitch
            solids.append(Box(bx, bx + BLOCK_SIDE_M, by, by + BLOCK_SIDE_M, float(tops[i, j])))
    return Terrain("blocks", tuple(solids), _line(0.5, x1 + 0.8), (-0.2, x1 + 1.8, -1.0, 1.0))


_FACTORIES: dict[str, Callable[[], Terrain]] = {
    "parcours": _parcours, "outdoor": _outdoor, "flat": _flat, "slope": _slope,
    "stairs": _stairs, "blocks": _blocks,
}


def make_terrain(name: str) -> Terrain:
    """Return the terrain called `name` (one of :data:`TERRAIN_NAMES`).

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones).
    """
    try:
        return _FACTORIES[name]()
    except KeyError:
        raise ValueError(f"unknown terrain {name!r}; expected one of "
                         f"{', '.join(TERRAIN_NAMES)}") from None
