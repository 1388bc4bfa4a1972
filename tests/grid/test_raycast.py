"""The exact 3D DDA against a brute-force segment/box reference, and its endpoint rules."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from aigtool.grid.blocks import BlockStore
from aigtool.grid.raycast import _code_tables, _entry, ray_cells

RES = (0.05, 0.05, 0.01)
ORIGIN = (-10, -8, -20)
SHAPE = (20, 16, 40)
EPS = 1e-7


def window_lo_hi() -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([o * r for o, r in zip(ORIGIN, RES, strict=True)])
    hi = np.array([(o + n) * r for o, n, r in zip(ORIGIN, SHAPE, RES, strict=True)])
    return lo, hi


def brute_force(p: np.ndarray, e: np.ndarray) -> set[tuple[int, int, int]]:
    """Every window cell whose box the segment p-e crosses with positive length."""
    lo_c = [max(o, math.floor(min(p[a], e[a]) / RES[a]))
            for a, o in enumerate(ORIGIN)]
    hi_c = [min(o + n - 1, math.floor(max(p[a], e[a]) / RES[a]))
            for a, (o, n) in enumerate(zip(ORIGIN, SHAPE, strict=True))]
    d = e - p
    out: set[tuple[int, int, int]] = set()
    for gx, gy, gz in itertools.product(*(range(lo_c[a], hi_c[a] + 1) for a in range(3))):
        cell = (gx, gy, gz)
        t0, t1 = 0.0, 1.0
        for a in range(3):
            lo, hi = cell[a] * RES[a], (cell[a] + 1) * RES[a]
            if d[a] == 0.0:
                if not lo <= p[a] < hi:
                    t0, t1 = 1.0, 0.0
                continue
            ta, tb = sorted(((lo - p[a]) / d[a], (hi - p[a]) / d[a]))
            t0, t1 = max(t0, ta), min(t1, tb)
        if t0 < t1:
            out.add(cell)
    return out


def generic(p: np.ndarray, e: np.ndarray) -> bool:
    """True when no crossing of the segment is (numerically) through an edge or corner."""
    d = e - p
    ts = []
    for a in range(3):
        for x in (p[a], e[a]):
            if abs(x / RES[a] - round(x / RES[a])) < 1e-6:
                return False
        if d[a] != 0.0:
            g0, g1 = sorted((p[a] / RES[a], e[a] / RES[a]))
            for g in range(math.ceil(g0), math.floor(g1) + 1):
                ts.append((g * RES[a] - p[a]) / d[a])
    lo, hi = window_lo_hi()
    for a in range(3):
        if d[a] != 0.0:
            ts.extend([(lo[a] - p[a]) / d[a], (hi[a] - p[a]) / d[a]])
    ts.sort()
    return all(b - a > 1e-9 for a, b in itertools.pairwise(ts))


coord = st.floats(min_value=-0.7, max_value=0.7, allow_nan=False)
zcoord = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False)
point = st.tuples(coord, coord, zcoord).map(lambda t: np.array(t) + np.array([EPS, 2 * EPS,
                                                                            3 * EPS]))


@settings(max_examples=300, deadline=None)
@given(point, point)
def test_dda_visits_exactly_the_brute_force_cells(p: np.ndarray, e: np.ndarray) -> None:
    assume(generic(p, e))
    rc = ray_cells(p, e, RES, ORIGIN, SHAPE)
    got = [tuple(c) for c in rc.cells.tolist()]
    assert len(set(got)) == len(got)
    expect = brute_force(p, e)
    origin_cell = tuple(math.floor(p[a] / RES[a]) for a in range(3))
    end_cell = tuple(math.floor(e[a] / RES[a]) for a in range(3))
    lo, hi = window_lo_hi()
    end_in = bool(np.all((e >= lo) & (e < hi)))
    origin_in = bool(np.all((p >= lo) & (p < hi)))
    if origin_cell != end_cell or not end_in:
        expect.discard(origin_cell)  # the origin's cell gets no free observation
    assert set(got) == expect
    # Traversal order: face neighbours, one step at a time.
    for a, b in itertools.pairwise(got):
        assert sum(abs(x - y) for x, y in zip(a, b, strict=True)) == 1
    assert rc.hit.sum() == (1 if end_in else 0)
    if end_in:
        assert got[-1] == end_cell and rc.hit[-1]
    assert rc.clipped == (not (origin_in and end_in))


def test_vertical_ray_walks_one_column() -> None:
    rc = ray_cells((0.012, 0.013, 0.1234), (0.012, 0.013, 0.0234), RES, ORIGIN, SHAPE)
    assert rc.cells[:, :2].tolist() == [[0, 0]] * 10
    assert rc.cells[:, 2].tolist() == list(range(11, 1, -1))  # origin cell 12 excluded
    assert rc.hit.tolist() == [False] * 9 + [True]
    assert not rc.clipped


def test_origin_cell_equal_to_hit_cell_gets_the_hit_only() -> None:
    rc = ray_cells((0.011, 0.012, 0.0031), (0.021, 0.022, 0.0061), RES, ORIGIN, SHAPE)
    assert rc.cells.tolist() == [[0, 0, 0]]
    assert rc.hit.tolist() == [True]


def test_hit_outside_the_window_gives_free_cells_up_to_the_border() -> None:
    rc = ray_cells((0.012, 0.013, 0.0055), (2.012, 0.013, 0.0055), RES, ORIGIN, SHAPE)
    assert not rc.hit.any()
    assert rc.clipped
    assert rc.cells[:, 0].tolist() == list(range(1, 10))  # up to the last column gx = 9
    assert rc.cells[0, 1] == 0 and rc.cells[0, 2] == 0


def test_origin_outside_enters_at_the_border() -> None:
    rc = ray_cells((-2.012, 0.013, 0.0055), (0.012, 0.013, 0.0055), RES, ORIGIN, SHAPE)
    assert rc.clipped
    assert rc.cells[:, 0].tolist() == list(range(-10, 1))  # from the first column gx = -10
    assert rc.hit.tolist() == [False] * 10 + [True]


def test_ray_missing_the_window_observes_nothing() -> None:
    rc = ray_cells((-2.0, 3.0, 0.0), (2.0, 3.0, 0.0), RES, ORIGIN, SHAPE)
    assert rc.cells.shape == (0, 3)
    assert rc.clipped


def test_edge_crossing_steps_x_then_y() -> None:
    # Exactly through the corner of columns: the deterministic tie rule steps x first.
    rc = ray_cells((0.025, 0.025, 0.0055), (0.125, 0.125, 0.0055), RES, ORIGIN, SHAPE)
    assert [tuple(c[:2]) for c in rc.cells.tolist()] == [(1, 0), (1, 1), (2, 1), (2, 2)]


@given(st.integers(-50, 50), st.integers(-50, 50), st.integers(-50, 50),
       st.integers(1, 9), st.integers(1, 9), st.integers(1, 9))
@settings(deadline=None)
def test_code_tables_equal_the_per_cell_neighbour_code(ox: int, oy: int, oz: int, nx: int,
                                                       ny: int, nz: int) -> None:
    geom = np.array([ox, oy, oz, nx, ny, nz], dtype=np.int64)
    bgeom = BlockStore((nx, ny, nz)).bgeom  # blocks of 1, 2, 4 or 8 cells per axis
    xt, yt, zt = _code_tables(geom, bgeom)
    for i, j, k in itertools.product(range(nx), range(ny), range(nz)):
        gx, gy, gz = ox + i, oy + j, oz + k
        sx, sy, sz = gx % nx, gy % ny, gz % nz
        f = (sx * ny + sy) * nz + sz
        assert _entry(f, gx, gy, gz, sx, sy, sz, geom, bgeom) == \
            f | ((xt[i] | yt[j] | zt[k]) << 48)
