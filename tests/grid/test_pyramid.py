"""2 x 2 merging: max of the defined heights, mean credibility with undefined as 0, pyramids."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from aigtool.grid.basemap import BaseMap
from aigtool.grid.globalmap import combined_raster
from aigtool.grid.pyramid import map_pyramid, merge2x2, pyramid

nan = np.nan


def test_merge_rule_on_a_known_block() -> None:
    elev = np.array([[0.10, nan, nan, nan],
                     [0.30, 0.20, nan, nan]])
    cred = np.array([[0.8, 0.0, 0.0, 0.0],
                     [0.4, 0.4, 0.0, 0.0]])
    lv = merge2x2(elev, cred, resolution_m=0.05)
    assert lv.elevation_m.shape == (1, 2)
    assert lv.elevation_m[0, 0] == pytest.approx(0.30)
    assert np.isnan(lv.elevation_m[0, 1])
    assert lv.credibility[0, 0] == pytest.approx((0.8 + 0.4 + 0.4) / 4)
    assert lv.credibility[0, 1] == 0.0
    assert lv.resolution_m == pytest.approx(0.10)
    assert lv.elevation_m.dtype == np.float32


def test_undefined_cells_count_zero_even_with_a_stale_credibility() -> None:
    lv = merge2x2(np.array([[1.0, nan], [nan, nan]]), np.array([[0.8, 0.9], [0.9, 0.9]]))
    assert lv.credibility[0, 0] == pytest.approx(0.2)


def test_odd_origin_and_size_align_blocks_to_even_indices() -> None:
    elev = np.arange(9, dtype=float).reshape(3, 3)
    lv = merge2x2(elev, np.ones((3, 3)), gx0=-1, gy0=1)
    # Cells -1 | 0 1 | in x and 1 | 2 3 | in y: the first block of each axis holds one cell.
    assert (lv.gx0, lv.gy0) == (-1, 0)
    assert lv.elevation_m.shape == (2, 2)
    np.testing.assert_allclose(lv.elevation_m, [[0.0, 2.0], [6.0, 8.0]])
    np.testing.assert_allclose(lv.credibility, [[0.25, 0.5], [0.5, 1.0]])


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 9), st.integers(1, 9)),
                  elements=st.one_of(st.just(nan), st.floats(-2, 2))),
       st.integers(-5, 5), st.integers(-5, 5))
def test_merge_against_a_cell_loop(elev: np.ndarray, gx0: int, gy0: int) -> None:
    cred = np.where(np.isnan(elev), 0.0, 0.5)
    lv = merge2x2(elev, cred, gx0=gx0, gy0=gy0)
    for i in range(lv.elevation_m.shape[0]):
        for j in range(lv.elevation_m.shape[1]):
            heights, creds = [], []
            for gx in (2 * (lv.gx0 + i), 2 * (lv.gx0 + i) + 1):
                for gy in (2 * (lv.gy0 + j), 2 * (lv.gy0 + j) + 1):
                    a, b = gx - gx0, gy - gy0
                    if 0 <= a < elev.shape[0] and 0 <= b < elev.shape[1] and \
                            not np.isnan(elev[a, b]):
                        heights.append(elev[a, b])
                        creds.append(cred[a, b])
            if heights:
                assert lv.elevation_m[i, j] == pytest.approx(max(heights), abs=1e-6)
            else:
                assert np.isnan(lv.elevation_m[i, j])
            assert lv.credibility[i, j] == pytest.approx(sum(creds) / 4, abs=1e-6)


def test_pyramid_halves_until_one_cell() -> None:
    elev = np.zeros((8, 5))
    elev[7, 4] = 1.0
    levels = pyramid(elev, np.ones((8, 5)), resolution_m=0.05)
    assert [lv.elevation_m.shape for lv in levels] == [(8, 5), (4, 3), (2, 2), (1, 1)]
    assert levels[-1].elevation_m[0, 0] == 1.0
    assert levels[-1].resolution_m == pytest.approx(0.4)
    assert len(pyramid(elev, np.ones((8, 5)), levels=1)) == 2


def test_pyramid_straddling_zero_stops_when_it_cannot_shrink() -> None:
    levels = pyramid(np.zeros((2, 1)), np.ones((2, 1)), gx0=-1)
    assert levels[-1].elevation_m.shape == (2, 1)
    assert len(levels) == 1


def test_times_merge_as_the_newest_of_the_block() -> None:
    never = np.iinfo(np.int64).min
    t = np.array([[5, never, 9], [7, 3, never]], dtype=np.int64)
    lv = merge2x2(np.ones((2, 3)), np.ones((2, 3)), t_ns=t, gx0=0, gy0=1)
    # y blocks: cell 1 alone (cell 0 pads), then cells 2 and 3.
    assert lv.t_ns is not None and lv.t_ns.tolist() == [[7, 9]]
    assert merge2x2(np.ones((2, 2)), np.ones((2, 2))).t_ns is None
    with pytest.raises(ValueError, match="t_ns must have shape"):
        merge2x2(np.ones((2, 2)), np.ones((2, 2)), t_ns=np.zeros((3, 2)))


def test_map_pyramid_merges_the_global_map_and_the_window(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())  # window cells [-10, 10) x [-10, 10), 5 cm
    g = bmap.global_map
    g.merge(-30, -10, np.full((8, 6), 0.10), np.full((8, 6), 0.6), 100)
    g.merge(-26, -10, np.full((2, 2), 0.40), np.full((2, 2), 0.8), 200)
    # A surface in the window, newer than anything in the global map.
    s = bmap.slot(4, 4, bmap.origin_index[2] + 30)
    with bmap.edit() as c:
        c["occ"][s], c["cred"][s], c["t_last_ns"][s] = 0.95, 0.5, 300
    levels = map_pyramid(g, bmap)
    base = combined_raster(g, bmap)
    assert levels[0].elevation_m.tobytes() == base.elevation_m.tobytes()
    assert (levels[0].gx0, levels[0].gy0) == (-30, -10)
    assert [lv.resolution_m for lv in levels[:3]] == pytest.approx([0.05, 0.1, 0.2])
    # Every level against the merge rule applied to the level before it.
    for fine, coarse in zip(levels, levels[1:], strict=False):
        want = merge2x2(fine.elevation_m, fine.credibility, gx0=fine.gx0, gy0=fine.gy0,
                        resolution_m=fine.resolution_m, t_ns=fine.t_ns)
        assert coarse.elevation_m.tobytes() == want.elevation_m.tobytes()
        assert coarse.credibility.tobytes() == want.credibility.tobytes()
        assert coarse.t_ns is not None and want.t_ns is not None
        assert coarse.t_ns.tolist() == want.t_ns.tolist()
    # Level 2 cell (-7, -3) covers level-0 cells [-28, -24) x [-12, -8): the higher patch.
    lv2 = levels[2]
    i, j = -7 - lv2.gx0, -3 - lv2.gy0
    assert lv2.elevation_m[i, j] == pytest.approx(0.40)
    assert lv2.t_ns is not None and lv2.t_ns[i, j] == 200
    assert lv2.credibility[i, j] == pytest.approx((4 * 0.8 + 4 * 0.6) / 16)
    # The window's surface reaches the coarse levels with its time.
    lv1 = levels[1]
    assert lv1.t_ns is not None and lv1.t_ns[2 - lv1.gx0, 2 - lv1.gy0] == 300
    # Levels align to the unbounded cell indices: another box of the same maps gives the same
    # coarse cells wherever both boxes cover a whole block.
    part = map_pyramid(g, bmap, box=(-32, -16, 0, 0), levels=2)[2]
    full = levels[2]
    assert (part.gx0, part.gy0, full.gx0, full.gy0) == (-8, -4, -8, -3)
    np.testing.assert_array_equal(part.elevation_m[:, 1:], full.elevation_m[:8, :3])
    np.testing.assert_array_equal(part.credibility[:, 1:], full.credibility[:8, :3])
