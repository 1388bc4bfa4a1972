"""2 x 2 merging: max of the defined heights, mean credibility with undefined as 0, pyramids."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from aigtool.grid.pyramid import merge2x2, pyramid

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
