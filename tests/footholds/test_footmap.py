"""Alg. 1 for one foot: foot map geometry, the reach range, the global-map fallback."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aigtool.config import Config
from aigtool.footholds import cell_centres_xy_m, foot_map, foot_map_cells
from aigtool.grid.basemap import BaseMap
from aigtool.grid.globalmap import GlobalMap


def _bmap() -> BaseMap:
    # 1 m x 1 m x 0.5 m window around the origin, no gains needed (cells are set by hand)
    grid = dataclasses.replace(Config().grid, size_xy_m=1.0, height_span_m=0.5,
                               height_below_m=0.3, z_scroll_step_m=0.1)
    return BaseMap(grid, center_m=(0.0, 0.0, 0.0))


def _set(bmap: BaseMap, gx: int, gy: int, gz: int, occ: float, cred: float) -> None:
    s = bmap.slot(gx, gy, gz)
    with bmap.edit() as c:
        c["occ"][s] = occ
        c["cred"][s] = cred


def test_default_size_is_seven_by_seven() -> None:
    assert foot_map_cells(0.35, 0.05) == 7
    c = cell_centres_xy_m((0.0, 0.0), 7, 0.05)
    assert c.shape == (7, 7, 2)
    np.testing.assert_allclose(c[0, 0], [0.025, 0.025])
    np.testing.assert_allclose(c[6, 2], [0.325, 0.125])
    with pytest.raises(ValueError, match="smaller than one"):
        foot_map_cells(0.01, 0.05)


def test_floor_and_reach_range() -> None:
    bmap = _bmap()
    # floor at cell z = 0 (centre 0.005 m) under every column of a 7 x 7 map centred on
    # (0.175, 0.175): columns 0..6
    for gx in range(7):
        for gy in range(7):
            _set(bmap, gx, gy, 0, 0.9, 0.5)
    # a box top at z = 0.195 m (cell 19) over column (3, 3): too high for reach_up 0.15
    _set(bmap, 3, 3, 19, 0.9, 0.8)
    # a box top at z = 0.105 m over column (4, 4): reachable
    _set(bmap, 4, 4, 10, 0.9, 0.7)
    fm = foot_map(bmap, bmap.global_map, (0.175, 0.175), 0.0, map_size_m=0.35, cell_m=0.05,
                  reach_up_m=0.15, reach_down_m=0.2)
    assert fm.n == 7 and fm.defined.all()
    np.testing.assert_allclose(fm.origin_xy_m, [0.0, 0.0], atol=1e-12)
    # too high: the floor below it is the highest cell in reach
    assert fm.elevation_m[3, 3] == pytest.approx(0.005)
    assert fm.credibility[3, 3] == pytest.approx(0.5)
    assert fm.elevation_m[4, 4] == pytest.approx(0.105)
    assert fm.credibility[4, 4] == pytest.approx(0.7)
    # a foot standing at 0.1 m with reach_down 0.05: the floor is out of reach -> undefined
    fm = foot_map(bmap, bmap.global_map, (0.175, 0.175), 0.1, map_size_m=0.35, cell_m=0.05,
                  reach_up_m=0.15, reach_down_m=0.05)
    assert fm.defined.sum() == 2
    assert np.isnan(fm.elevation_m[0, 0]) and fm.credibility[0, 0] == 0.0
    assert fm.elevation_m[3, 3] == pytest.approx(0.195)


def test_columns_outside_the_window_fall_back_to_the_global_map() -> None:
    bmap = _bmap()  # window x, y in [-0.5, 0.5)
    gmap = bmap.global_map
    # global surface at 0.02 m over columns x = 10..16 (0.5..0.85 m), y = 0..6
    gmap.merge(10, 0, np.full((7, 7), 0.02), np.full((7, 7), 0.6), 1)
    gmap.merge(16, 0, np.full((1, 7), 0.5), np.full((1, 7), 0.9), 1)  # out of reach
    fm = foot_map(bmap, gmap, (0.675, 0.175), 0.0, map_size_m=0.35, cell_m=0.05,
                  reach_up_m=0.15, reach_down_m=0.2)
    assert fm.defined[:6].all() and not fm.defined[6].any()
    np.testing.assert_allclose(fm.elevation_m[:6], 0.02)
    np.testing.assert_allclose(fm.credibility[:6], 0.6, rtol=1e-6)


def test_no_map_yet_gives_an_undefined_map() -> None:
    fm = foot_map(None, GlobalMap(0.05), (0.0, 0.0), 0.0, map_size_m=0.35, cell_m=0.05,
                  reach_up_m=0.15, reach_down_m=0.2)
    assert not fm.defined.any() and (fm.credibility == 0).all()
