"""Index arithmetic: positions, unbounded cell indices and ring-buffer slots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.grid.index import (
    cell_center_m,
    cell_index,
    cell_index_nb,
    cell_lower_m,
    in_window,
    storage_index,
    storage_index_nb,
    storage_slices,
    window_index,
    window_origin_centered,
)

RES = st.sampled_from([0.01, 0.05, 0.025, 0.1, 0.3])
IDX = st.integers(min_value=-10**7, max_value=10**7)


def test_cell_index_is_floor_including_negatives() -> None:
    x = np.array([-0.051, -0.05, -0.001, 0.0, 0.001, 0.049, 0.051, 1.0])
    assert cell_index(x, 0.05).tolist() == [-2, -1, -1, 0, 0, 0, 1, 20]
    assert cell_index(x, 0.05).dtype == np.int64


def test_centre_and_lower_boundary() -> None:
    assert cell_center_m(np.array([-1, 0, 3]), 0.05).tolist() == pytest.approx([-0.025, 0.025,
                                                                                0.175])
    assert cell_lower_m(np.array([-1, 0, 3]), 0.05).tolist() == pytest.approx([-0.05, 0.0, 0.15])


@settings(deadline=None)  # the first call loads the numba cache
@given(IDX, RES)
def test_index_centre_round_trip(g: int, res: float) -> None:
    assert int(cell_index(cell_center_m(g, res), res)) == g
    assert cell_index_nb(float(cell_center_m(g, res)), res) == g


@settings(deadline=None)
@given(st.floats(min_value=-1e4, max_value=1e4, allow_nan=False), RES)
def test_position_lies_in_its_cell(x: float, res: float) -> None:
    g = int(cell_index(x, res))
    assert cell_lower_m(g, res) - 1e-9 <= x < cell_lower_m(g + 1, res) + 1e-9
    assert cell_index_nb(x, res) == g


@settings(deadline=None)
@given(IDX, st.integers(min_value=1, max_value=1000))
def test_storage_index_is_nonnegative_modulo(g: int, n: int) -> None:
    s = int(storage_index(g, n))
    assert 0 <= s < n
    assert (g - s) % n == 0
    assert storage_index_nb(g, n) == s


@given(IDX, st.integers(min_value=1, max_value=300))
def test_window_slots_are_a_bijection(origin: int, n: int) -> None:
    g = np.arange(origin, origin + n)
    slots = storage_index(g, n)
    assert sorted(slots.tolist()) == list(range(n))
    assert in_window(g, origin, n).all()
    assert not in_window(np.array([origin - 1, origin + n]), origin, n).any()
    assert window_index(g, origin).tolist() == list(range(n))


@given(IDX, st.integers(min_value=1, max_value=300), st.integers(min_value=-400, max_value=400))
def test_scroll_keeps_slots_of_cells_that_stay(origin: int, n: int, shift: int) -> None:
    # The slot of a cell depends on the cell alone, so a cell present in both windows keeps it.
    stay = np.arange(max(origin, origin + shift), min(origin + n, origin + shift + n))
    assert (storage_index(stay, n) == np.mod(stay, n)).all()


@given(IDX, st.integers(min_value=1, max_value=500))
def test_centred_window_holds_its_centre(c: int, n: int) -> None:
    o = window_origin_centered(c, n)
    assert o <= c < o + n
    assert c - o == n // 2


@given(IDX, st.integers(min_value=1, max_value=300), st.data())
def test_storage_slices_cover_exactly_the_slots_of_a_range(first: int, n: int,
                                                           data: st.DataObject) -> None:
    length = data.draw(st.integers(min_value=0, max_value=n))
    slices = storage_slices(first, first + length, n)
    assert len(slices) <= 2
    slots = [s for sl in slices for s in range(n)[sl]]
    assert slots == storage_index(np.arange(first, first + length), n).tolist()


def test_storage_slices_reject_a_range_longer_than_the_ring() -> None:
    with pytest.raises(ValueError, match="does not fit"):
        storage_slices(0, 11, 10)
