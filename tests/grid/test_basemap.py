"""The ring-buffer base map: geometry, scrolling, projection on scroll, layers and determinism."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.errors import MapFileError
from aigtool.grid.basemap import BaseMap
from aigtool.grid.cells import T_NEVER_NS
from aigtool.grid.integrate import Integrator, integrate_foot, integrate_rays
from aigtool.grid.mapfile import decode_map, encode_map

NAMES = ("occ", "cred", "count", "t_last_ns", "sensor_mask")
FRESH = {"occ": 0.5, "cred": 0.0, "count": 0, "t_last_ns": int(T_NEVER_NS), "sensor_mask": 0}


def fill_random(bmap: BaseMap, seed: int) -> None:
    rng = np.random.default_rng(seed)
    with bmap.edit() as c:
        c["occ"] = rng.uniform(0, 1, bmap.shape)
        c["cred"] = rng.uniform(0, 1, bmap.shape)
        c["count"] = rng.integers(1, 500, bmap.shape)
        c["t_last_ns"] = rng.integers(0, 10**12, bmap.shape)
        c["sensor_mask"] = rng.integers(1, 16, bmap.shape)


def scan(bmap: BaseMap, model: Integrator, seed: int, t_ns: int) -> None:
    rng = np.random.default_rng(seed)
    (xl, xh), (yl, yh), (zl, zh) = bmap.bounds_m()
    cx, cy = (xl + xh) / 2, (yl + yh) / 2
    origins = np.array([[cx + 0.011, cy + 0.017, zl + 0.8 * (zh - zl)]])
    ends = np.c_[rng.uniform(xl, xh, 200), rng.uniform(yl, yh, 200),
                 rng.uniform(zl, zl + 0.3 * (zh - zl), 200)]
    integrate_rays(bmap, model, np.repeat(origins, 200, axis=0), ends, kind=0, t_ns=t_ns,
                   motion=0.1)


def test_default_geometry_and_memory_per_cell(integrator: Integrator) -> None:
    bmap = BaseMap(Config().grid, center_m=(1.0, -2.0, 0.15))
    assert bmap.shape == (160, 160, 200)
    assert bmap.resolution_m == pytest.approx((0.05, 0.05, 0.01))
    # Blocks of 16 x 16 x 8 cells; nothing but the block table (and the fresh block 0) before
    # the first measurement: 4 bytes per block of the window, 10 x 10 x 25 blocks; a cell is
    # its 15-byte record and its mark byte, a block's link row 32 bytes, and the counters and
    # the table of batch times (int64) 8 + 1 words ("never").
    assert bmap.blocks.block == (16, 16, 8) and bmap.blocks.blocks_in_use == 0
    assert bmap.cell_nbytes() == 10 * 10 * 25 * 4 + 2048 * 16 + 32 + 9 * 8
    integrate_rays(bmap, integrator, [[1.0, -2.0, 0.3]], [[1.01, -2.0, 0.26]], kind=0, t_ns=1,
                   motion=0.0)  # five cells of one block
    assert bmap.blocks.blocks_in_use == 1
    assert bmap.cell_nbytes() == 10 * 10 * 25 * 4 + 2 * (2048 * 16 + 32) + 10 * 8
    # Body cell (20, -40, 15) at window position (80, 80); the z anchor is the multiple of the
    # 25-cell step nearest cell 15, i.e. 25, and the window reaches 120 cells below it.
    assert bmap.origin_index == (20 - 80, -40 - 80, 25 - 120)
    assert bmap.cell(20, -40, 15) == FRESH


def test_config_that_is_not_whole_cells_is_rejected(small_grid: Any) -> None:
    with pytest.raises(ValueError, match="grid.size_xy_m"):
        BaseMap(small_grid(size_xy_m=1.02))


@settings(max_examples=40, deadline=None)
@given(st.integers(-25, 25), st.integers(-25, 25), st.floats(-0.6, 0.6), st.integers(0, 99))
def test_scroll_keeps_every_staying_cell_bit_for_bit(small_grid: Any, dx: int,
                                                    dy: int, z_m: float, seed: int) -> None:
    bmap = BaseMap(small_grid(), center_m=(0.01, 0.01, 0.0))
    fill_random(bmap, seed)
    old_origin = bmap.origin_index
    old = {n: bmap.window_array(n) for n in NAMES}
    rep = bmap.move_to((0.01 + dx * 0.05, 0.01 + dy * 0.05, z_m))
    new_origin = bmap.origin_index
    assert rep.shift_cells == tuple(b - a for a, b in zip(old_origin, new_origin, strict=True))
    new = {n: bmap.window_array(n) for n in NAMES}
    lo = [max(a, b) for a, b in zip(old_origin, new_origin, strict=True)]
    hi = [min(a, b) + n for a, b, n in zip(old_origin, new_origin, bmap.shape, strict=True)]
    stay = np.zeros(bmap.shape, dtype=bool)
    if all(h > lw for lw, h in zip(lo, hi, strict=True)):
        so = tuple(slice(lw - o, h - o) for lw, h, o in zip(lo, hi, old_origin, strict=True))
        sn = tuple(slice(lw - o, h - o) for lw, h, o in zip(lo, hi, new_origin, strict=True))
        for n in NAMES:
            assert new[n][sn].tobytes() == old[n][so].tobytes(), n
        stay[sn] = True
    for n in NAMES:  # every cell that entered the window is fresh
        assert (new[n][~stay] == FRESH[n]).all(), n
    left = sum(b.n_cells for b in rep.left)
    assert left == bmap.n_cells - int(stay.sum())


def test_z_window_follows_the_body_with_hysteresis(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())  # 1 cm cells, steps of 10 cells, 30 cells below
    assert bmap.origin_index[2] == -30
    assert not bmap.move_to((0.0, 0.0, 0.095)).moved  # 9.5 cm: less than a step away
    rep = bmap.move_to((0.0, 0.0, 0.104))  # 10 cells above the anchor: one step up
    assert rep.shift_cells == (0, 0, 10) and bmap.origin_index[2] == -20
    assert not bmap.move_to((0.0, 0.0, 0.055)).moved  # back within a step: stays put
    bmap.move_to((0.0, 0.0, -0.262))  # far down: the nearest multiple of the step (-30)
    assert bmap.z_anchor_index == -30 and bmap.origin_index[2] == -60


def surface_column(bmap: BaseMap, gx: int, gy: int, gz: int, cred: float, t_ns: int) -> None:
    s = bmap.slot(gx, gy, gz)
    with bmap.edit() as c:
        c["occ"][s], c["cred"][s], c["count"][s], c["t_last_ns"][s] = 0.9, cred, 3, t_ns


def test_columns_leaving_in_xy_land_in_the_global_map_first(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    ox, oy, oz = bmap.origin_index
    surface_column(bmap, ox, oy + 3, oz + 12, 0.7, 42)  # first x column: leaves at dx = +1
    surface_column(bmap, ox + 5, oy, oz + 7, 0.6, 43)  # first y column: leaves at dy = +1
    rep = bmap.move_to((0.05, 0.05, 0.0))
    assert rep.shift_cells == (1, 1, 0)
    assert rep.columns_projected == 2
    r = bmap.global_map.raster(ox, oy, 6, 6)
    assert r.elevation_m[0, 3] == pytest.approx((oz + 12.5) * 0.01)
    assert r.credibility[0, 3] == pytest.approx(0.7) and r.t_ns[0, 3] == 42
    assert r.elevation_m[5, 0] == pytest.approx((oz + 7.5) * 0.01) and r.t_ns[5, 0] == 43
    assert np.isfinite(r.elevation_m).sum() == 2
    # The slots now hold the cells that entered on the far side, fresh.
    assert bmap.cell(ox + 20, oy + 3, oz + 12) == FRESH
    boxes = {(b.x0, b.x1, b.y0, b.y1) for b in rep.left}
    assert boxes == {(ox, ox + 1, oy, oy + 20), (ox + 1, ox + 20, oy, oy + 1)}


def test_z_shift_projects_the_whole_window_then_clears(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    ox, oy, oz = bmap.origin_index
    surface_column(bmap, ox + 4, oy + 4, oz + 2, 0.5, 7)  # leaves when the window moves up
    surface_column(bmap, ox + 6, oy + 6, oz + 30, 0.8, 8)  # stays
    rep = bmap.move_to((0.0, 0.0, 0.2))
    assert rep.shift_cells == (0, 0, 20)
    assert rep.columns_projected == 2
    r = bmap.global_map.raster(ox, oy, 20, 20)
    assert r.elevation_m[4, 4] == pytest.approx((oz + 2.5) * 0.01)
    assert r.elevation_m[6, 6] == pytest.approx((oz + 30.5) * 0.01)
    assert bmap.cell(ox + 6, oy + 6, oz + 30)["occ"] == pytest.approx(0.9)
    assert [(b.z0, b.z1) for b in rep.left] == [(oz, oz + 20)]
    with pytest.raises(IndexError):
        bmap.cell(ox + 4, oy + 4, oz + 2)


def test_teleport_clears_everything_after_projecting(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    ox, oy, oz = bmap.origin_index
    surface_column(bmap, ox + 9, oy + 9, oz + 20, 0.4, 1)
    rep = bmap.move_to((100.0, 100.0, 0.0))
    assert rep.columns_projected == 1 and sum(b.n_cells for b in rep.left) == bmap.n_cells
    for n in NAMES:
        assert (getattr(bmap, n) == FRESH[n]).all()


def test_layers_round_trip_is_exact(integrator: Integrator, small_grid: Any) -> None:
    bmap = BaseMap(small_grid(), center_m=(0.3, -0.2, 0.0))
    scan(bmap, integrator, 1, 10**9)
    bmap.move_to((0.47, -0.31, 0.13))
    scan(bmap, integrator, 2, 2 * 10**9)
    layers, meta = bmap.to_layers()
    back = BaseMap.from_layers(layers, meta)
    assert back.origin_index == bmap.origin_index and back.z_anchor_index == bmap.z_anchor_index
    for n in NAMES:
        assert getattr(back, n).tobytes() == getattr(bmap, n).tobytes()
    # The restored map keeps working identically.
    scan(bmap, integrator, 3, 3 * 10**9)
    scan(back, integrator, 3, 3 * 10**9)
    assert encode_map(*bmap.to_layers()) == encode_map(*back.to_layers())
    layers2, meta2 = decode_map(encode_map(layers, meta), "mem.aig")
    assert BaseMap.from_layers(layers2, meta2).to_layers()[1] == meta



def test_layer_views_unroll_the_same_layers_and_bytes(integrator: Integrator,
                                                     small_grid: Any) -> None:
    from collections import ChainMap

    bmap = BaseMap(small_grid(), center_m=(0.3, -0.2, 0.0))
    scan(bmap, integrator, 1, 10**9)
    bmap.move_to((0.47, -0.31, 0.13))
    scan(bmap, integrator, 2, 2 * 10**9)
    layers, meta = bmap.to_layers()
    views = bmap.layer_views()
    assert list(views) == list(layers) and len(views) == len(layers)
    for name, arr in layers.items():
        assert views[name].dtype == arr.dtype and views[name].tobytes() == arr.tobytes()
    assert bmap.layers_meta() == meta
    g_layers, g_meta = bmap.global_map.to_layers()
    # what the build hands the map writer: the global layers and the views, chained
    eager = encode_map({**layers, **g_layers}, {**meta, **g_meta})
    assert encode_map(ChainMap(g_layers, views), {**meta, **g_meta}) == eager
    with pytest.raises(KeyError):
        views["base/nope"]

def test_layers_are_in_window_order(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    bmap.move_to((0.37, 0.61, 0.0))
    ox, oy, oz = bmap.origin_index
    s = bmap.slot(ox, oy, oz)
    with bmap.edit() as c:
        c["occ"][s] = 0.125
    layers, _ = bmap.to_layers()
    assert layers["base/occ"][0, 0, 0] == 0.125
    assert s != (0, 0, 0)  # the ring is rotated, the layer is not


def test_from_layers_errors(small_grid: Any) -> None:
    layers, meta = BaseMap(small_grid()).to_layers()
    with pytest.raises(MapFileError, match="m.aig: layer 'base/count' missing"):
        BaseMap.from_layers({k: v for k, v in layers.items() if k != "base/count"}, meta,
                            source="m.aig")
    bad = dict(layers, **{"base/occ": layers["base/occ"].astype(np.float64)})
    with pytest.raises(MapFileError, match="layer 'base/occ' expected float32"):
        BaseMap.from_layers(bad, meta, source="m.aig")
    with pytest.raises(MapFileError, match="expected meta 'base'"):
        BaseMap.from_layers(layers, {"global": {}}, source="m.aig")


def test_same_batches_give_byte_identical_maps(integrator: Any, small_grid: Any) -> None:
    blobs = []
    for _ in range(2):
        bmap = BaseMap(small_grid())
        for k in range(4):
            bmap.move_to((0.07 * k, -0.05 * k, 0.04 * k))
            scan(bmap, integrator, k, (k + 1) * 10**8)
            integrate_foot(bmap, integrator, (0.07 * k, 0.2, -0.1), 0.03,
                           t_ns=(k + 1) * 10**8 + 5, motion=0.0)
        layers, meta = bmap.to_layers()
        g_layers, g_meta = bmap.global_map.to_layers()
        blobs.append(encode_map({**layers, **g_layers}, {**meta, **g_meta}))
    assert blobs[0] == blobs[1]


def test_global_with_window_holds_the_window_and_leaves_the_map_alone(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    ox, oy, oz = bmap.origin_index
    surface_column(bmap, ox, oy + 3, oz + 12, 0.7, 42)  # leaves the window on the move
    bmap.move_to((0.05, 0.05, 0.0))
    surface_column(bmap, ox + 9, oy + 9, oz + 5, 0.8, 50)  # still in the window at the end
    before = bmap.global_map.to_layers()
    whole = bmap.global_with_window()
    r = whole.raster(ox, oy, 12, 12)
    assert r.elevation_m[0, 3] == pytest.approx((oz + 12.5) * 0.01)  # what scrolled out
    assert r.elevation_m[9, 9] == pytest.approx((oz + 5.5) * 0.01) and r.t_ns[9, 9] == 50
    assert np.isfinite(r.elevation_m).sum() == 2
    after = bmap.global_map.to_layers()  # the pipeline's own global map is unchanged
    assert before[1] == after[1]
    assert all(np.array_equal(before[0][k], after[0][k], equal_nan=True) for k in before[0])
    assert not np.isfinite(bmap.global_map.raster(ox + 9, oy + 9, 1, 1).elevation_m).any()
