"""Alg. 1 (elevation and credibility of columns) and analytic worlds scanned into the grid."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.grid.basemap import BaseMap
from aigtool.grid.cells import SENSOR_LASER, T_NEVER_NS
from aigtool.grid.elevation import column_elevation, z_range_cells
from aigtool.grid.integrate import Integrator, integrate_rays

FLOOR_M = -0.077
SCAN_PERIOD_NS = 200_000_000


def test_z_range_uses_cell_centres() -> None:
    assert z_range_cells(0.0, 0.1, 0.01) == (0, 9)  # centres 0.005 .. 0.095
    assert z_range_cells(0.005, 0.015, 0.01) == (0, 1)  # closed interval
    assert z_range_cells(-0.02, -0.011, 0.01) == (-2, -2)
    first, last = z_range_cells(0.001, 0.004, 0.01)
    assert first > last  # no centre inside
    with pytest.raises(ValueError, match="finite"):
        z_range_cells(0.0, np.inf, 0.01)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.3, 0.9), st.integers(-35, 25), st.integers(-35, 25))
def test_elevation_against_a_column_loop(small_grid: Any, seed: int, occ_min: float,
                                         z_a: int, z_b: int) -> None:
    bmap = BaseMap(small_grid())
    bmap.move_to((0.21, -0.13, 0.0))
    rng = np.random.default_rng(seed)
    with bmap.edit() as c:
        c["occ"] = (rng.uniform(0, 1, bmap.shape) ** 6).astype(np.float32)  # sparse surfaces
        c["cred"] = rng.uniform(0, 1, bmap.shape)
        c["t_last_ns"] = rng.integers(0, 10**9, bmap.shape)
    ox, oy, oz = bmap.origin_index
    nx, ny, nz = bmap.shape
    lo, hi = sorted((z_a, z_b))
    z_lo_m, z_hi_m = lo * 0.01, hi * 0.01 + 0.004
    col = column_elevation(bmap, ox - 2, oy - 1, nx + 4, ny + 2, z_lo_m=z_lo_m, z_hi_m=z_hi_m,
                           occ_min=occ_min)
    occ, cred, t = (bmap.window_array(n) for n in ("occ", "cred", "t_last_ns"))
    g_lo, g_hi = z_range_cells(z_lo_m, z_hi_m, 0.01)
    for i in range(nx + 4):
        for j in range(ny + 2):
            a, b = i - 2, j - 1
            if not (0 <= a < nx and 0 <= b < ny):
                assert np.isnan(col.elevation_m[i, j]) and col.credibility[i, j] == 0
                assert col.t_ns[i, j] == T_NEVER_NS
                continue
            ks = [k for k in range(nz) if g_lo <= oz + k <= g_hi]
            top = [k for k in ks if occ[a, b, k] >= occ_min]
            if top:
                assert col.elevation_m[i, j] == pytest.approx((oz + top[-1] + 0.5) * 0.01)
                assert col.credibility[i, j] == pytest.approx(cred[a, b, top[-1]])
            else:
                assert np.isnan(col.elevation_m[i, j]) and col.credibility[i, j] == 0
            assert col.t_ns[i, j] == (max(t[a, b, k] for k in ks) if ks else T_NEVER_NS)


# ---------------------------------------------------------------- analytic worlds


def scan_surface(bmap: BaseMap, model: Integrator, sensor_m: tuple[float, float, float],
                 height_m: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 rng: np.random.Generator, t_ns: int,
                 keep: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
    """One scan: a ray from the sensor to one jittered point on the surface of every column."""
    ox, oy, _ = bmap.origin_index
    nx, ny, _ = bmap.shape
    gx, gy = np.meshgrid(np.arange(ox, ox + nx), np.arange(oy, oy + ny), indexing="ij")
    x = (gx.ravel() + rng.uniform(0.1, 0.9, gx.size)) * 0.05
    y = (gy.ravel() + rng.uniform(0.1, 0.9, gy.size)) * 0.05
    ends = np.c_[x, y, height_m(x, y)]
    if keep is not None:
        ends = ends[keep(ends)]
    origins = np.broadcast_to(np.asarray(sensor_m), ends.shape)
    integrate_rays(bmap, model, origins, ends, kind=SENSOR_LASER, t_ns=t_ns, motion=0.0)


def surface(bmap: BaseMap) -> tuple[np.ndarray, np.ndarray]:
    ox, oy, _ = bmap.origin_index
    col = column_elevation(bmap, ox, oy, bmap.shape[0], bmap.shape[1])
    return col.elevation_m, col.credibility


def test_flat_floor_from_above(integrator: Integrator, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    rng = np.random.default_rng(5)
    creds = []
    for k in range(8):
        scan_surface(bmap, integrator, (0.011, 0.017, 0.15),
                     lambda x, y: np.full_like(x, FLOOR_M), rng, (k + 1) * SCAN_PERIOD_NS)
        elev, cred = surface(bmap)
        creds.append(float(cred.mean()))
    assert np.isfinite(elev).all()
    assert np.abs(elev - FLOOR_M).max() <= 0.005  # within half a 1 cm cell
    assert all(b > a for a, b in zip(creds, creds[1:], strict=False))  # rises with every scan
    assert creds[-1] > bmap.cred_min > creds[0]


def test_ten_centimetre_step(integrator: Integrator, small_grid: Any) -> None:
    edge_m, upper_m = 0.0123, FLOOR_M + 0.10
    bmap = BaseMap(small_grid())
    rng = np.random.default_rng(6)

    def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.where(x >= edge_m, upper_m, FLOOR_M)

    for k in range(6):  # the sensor stands over the lower level, so nothing is occluded
        scan_surface(bmap, integrator, (-0.3, 0.013, 0.15), height, rng, (k + 1) * SCAN_PERIOD_NS)
    elev, _ = surface(bmap)
    ox = bmap.origin_index[0]
    lower = np.abs(elev - FLOOR_M) <= 0.005
    upper = np.abs(elev - upper_m) <= 0.005
    assert (lower | upper).all()
    # Each row: lower columns, then upper columns; the edge within one cell of the truth.
    for j in range(elev.shape[1]):
        first_upper = int(np.argmax(upper[:, j]))
        assert upper[first_upper:, j].all() and lower[:first_upper, j].all()
        assert abs((ox + first_upper) * 0.05 - edge_m) <= 0.05


def test_removed_box_clears_after_pass_through(integrator: Integrator, small_grid: Any) -> None:
    box_lo, box_hi, box_top_m = -0.1, 0.1, 0.053
    sensor = (0.011, 0.017, 0.15)
    bmap = BaseMap(small_grid())
    rng = np.random.default_rng(7)

    def in_box(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x >= box_lo) & (x < box_hi) & (y >= box_lo) & (y < box_hi)

    def with_box(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.where(in_box(x, y), box_top_m, FLOOR_M)

    def unoccluded(ends: np.ndarray) -> np.ndarray:
        # Floor points whose ray would pass through the box are not seen while it stands.
        s = np.asarray(sensor)
        t = (box_top_m - s[2]) / (ends[:, 2] - s[2])
        p = s + t[:, None] * (ends - s)
        on_top = ends[:, 2] == box_top_m
        return on_top | ~in_box(p[:, 0], p[:, 1])

    t = 0
    for _ in range(6):
        t += SCAN_PERIOD_NS
        scan_surface(bmap, integrator, sensor, with_box, rng, t, keep=unoccluded)
    elev, _ = surface(bmap)
    ox, oy, _ = bmap.origin_index
    box_cols = (slice(-2 - ox, 2 - ox), slice(-2 - oy, 2 - oy))
    np.testing.assert_allclose(elev[box_cols], 0.055)  # the box top (cell 5.0-6.0 cm)
    box_cells = [(gx, gy, 5) for gx in range(-2, 2) for gy in range(-2, 2)]
    scans_needed = None
    for k in range(40):
        t += SCAN_PERIOD_NS
        scan_surface(bmap, integrator, sensor, lambda x, y: np.full_like(x, FLOOR_M), rng, t)
        if all(bmap.cell(*c)["occ"] < bmap.occ_min for c in box_cells):
            scans_needed = k + 1
            break
    assert scans_needed is not None, "the removed box did not clear in 40 scans"
    for _ in range(3):
        t += SCAN_PERIOD_NS
        scan_surface(bmap, integrator, sensor, lambda x, y: np.full_like(x, FLOOR_M), rng, t)
    elev, _ = surface(bmap)
    assert np.abs(elev[box_cols] - FLOOR_M).max() <= 0.005
