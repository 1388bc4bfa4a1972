"""The cells' table of batch times: a cell holds the index of its last batch's time, exact by
construction, the table compacted when it is full, read back from map layers (docs/storage.md,
"The cell record")."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.grid.basemap import BaseMap
from aigtool.grid.blocks import MIN_TIME_LIMIT, TIMES
from aigtool.grid.cells import CELL_DTYPE, CELL_LAYERS, T_NEVER_NS
from aigtool.grid.integrate import Integrator, integrate_foot, integrate_rays
from aigtool.grid.models import make_baseline

NAMES = [n for n, _, _ in CELL_LAYERS]
# Batch times that go back and forth and repeat, as interleaved sensors' stamps may.
TIMES_NS = [5, 3_000_000_000, 2_000_000_000, 2_000_000_000, 7 * 10**9, 1, 7 * 10**9 + 1,
            2**62, 4 * 10**9, 4 * 10**9 + 3, 11 * 10**9, 12 * 10**9]


def steps(bmap: BaseMap, model: Any, ks: range, seed: int, *, squeeze: bool = False) -> None:
    """Scans and feet from a moving sensor at the times TIMES_NS[k] (scrolling as it goes).

    With `squeeze` the table's limit is set to the times it holds before every batch, so that
    each new time compacts it first.
    """
    rng = np.random.default_rng(seed)
    for k in ks:
        c = np.array([0.03 * k, -0.02 * k, 0.04 * (k % 3)])
        bmap.move_to(c)
        (xl, xh), (yl, yh), (zl, zh) = bmap.bounds_m()
        ends = np.c_[rng.uniform(xl - 0.2, xh + 0.2, 150), rng.uniform(yl - 0.2, yh + 0.2, 150),
                     rng.uniform(zl - 0.1, zh + 0.1, 150)]
        for j, t in enumerate((TIMES_NS[k], TIMES_NS[k] + 17)):
            if squeeze:
                bmap.blocks.state[3] = bmap.blocks.state[2]
            if j == 0:
                integrate_rays(bmap, model, np.repeat([c + [0.011, 0.013, 0.2]], 150, axis=0),
                               ends, kind=k % 4, t_ns=t, motion=0.3)
            else:
                integrate_foot(bmap, model, c + [0.1, 0.0, -0.2], 0.03, t_ns=t, motion=0.0)


def layers_of(bmap: BaseMap) -> list[bytes]:
    return [bmap.window_array(n).tobytes() for n in NAMES]


def alive_times(bmap: BaseMap) -> set[int]:
    t = bmap.window_array("t_last_ns")
    return {int(v) for v in np.unique(t)} | {int(T_NEVER_NS)}


def test_the_record_is_15_bytes_with_a_time_index() -> None:
    assert CELL_DTYPE.itemsize == 15 and CELL_DTYPE.fields["t_idx"][0] == np.uint32


@pytest.mark.parametrize("model_name", ["aig", "logodds", "vfh", "kalman", "constant"])
def test_compacting_the_table_changes_no_bit(integrator: Integrator, small_grid: Any,
                                             model_name: str) -> None:
    def model() -> Any:
        return integrator if model_name == "aig" else make_baseline(model_name)

    plain, squeezed = BaseMap(small_grid()), BaseMap(small_grid())
    steps(plain, model(), range(len(TIMES_NS)), 3)
    steps(squeezed, model(), range(len(TIMES_NS)), 3, squeeze=True)
    assert layers_of(squeezed) == layers_of(plain)
    t = plain.window_array("t_last_ns")
    assert len(set(np.unique(t).tolist()) & set(TIMES_NS)) > 3  # the times are the batches'
    # Without compaction every batch appended its time (a time is only reused when it is the
    # table's last one, and the repeat came after a foot's); the squeezed table holds the times
    # still alive and the last batch's, in the order they came.
    assert plain.blocks.times.size == 1 + 2 * len(TIMES_NS)
    kept = [int(v) for v in squeezed.blocks.times]
    assert kept[0] == T_NEVER_NS and set(kept) <= alive_times(squeezed) | {TIMES_NS[-1] + 17}
    assert alive_times(squeezed) <= set(kept)
    assert kept[1:] == [v for v in plain.blocks.times.tolist()[1:] if v in set(kept)]


def test_a_full_table_is_compacted_to_twice_the_times_alive(integrator: Integrator,
                                                            small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    st = bmap.blocks
    assert int(st.state[3]) == MIN_TIME_LIMIT and int(st.state[TIMES]) == T_NEVER_NS
    o = [[0.012, 0.013, 0.1555]]
    for k in range(6):  # the same column again and again: one time alive at a time
        st.state[3] = st.state[2]
        integrate_rays(bmap, integrator, o, [[0.012, 0.013, 0.0555]], kind=0, t_ns=10 + k,
                       motion=0.0)
        # compacted before the batch writes: the previous batch's time is still alive then
        assert st.times.tolist() == [T_NEVER_NS, *range(max(10, 9 + k), 11 + k)]
    assert int(st.state[3]) == MIN_TIME_LIMIT  # 2 x 2 times alive, at least the minimum
    assert st.times_nbytes() == (TIMES + 3) * 8  # the table's high water: never, two times


def test_a_map_read_back_continues_bit_for_bit(integrator: Integrator, small_grid: Any) -> None:
    first = BaseMap(small_grid())
    steps(first, integrator, range(6), 5)
    layers, meta = first.to_layers()
    again = BaseMap.from_layers(layers, meta)
    # The table read back holds each time alive once, ascending (not the batches' order).
    assert again.blocks.times.tolist() == sorted(alive_times(first))
    assert layers_of(again) == layers_of(first)
    steps(first, integrator, range(6, len(TIMES_NS)), 6)
    steps(again, integrator, range(6, len(TIMES_NS)), 6)
    assert layers_of(again) == layers_of(first)


def test_a_python_model_writes_times_through_the_record(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    rec = bmap.blocks.record(1, 2, 3)
    rec["t_last_ns"], rec["count"] = 123_456_789_012, 4
    assert rec["t_last_ns"] == 123_456_789_012 and rec["count"] == 4
    assert bmap.blocks.times.tolist() == [T_NEVER_NS, 123_456_789_012]
    cell = bmap.cell(*(o + s for o, s in zip(bmap.origin_index, (1, 2, 3), strict=True)))
    assert cell["t_last_ns"] == 123_456_789_012 or bmap.origin_index != (0, 0, 0)
    assert int(bmap.t_last_ns[1, 2, 3]) == 123_456_789_012 and int(bmap.count[1, 2, 3]) == 4


def test_a_batch_split_over_threads_registers_its_time_once(gains: Any, small_grid: Any
                                                             ) -> None:
    # Large ray batches (their compute split over two threads) with the table full before each:
    # the compaction runs once, before the threads, so the bytes are those of one thread.
    def run(threads: int, squeeze: bool) -> list[bytes]:
        bmap = BaseMap(small_grid(size_xy_m=4.0), center_m=(0.0, 0.0, 0.0))
        model = Integrator(gains, threads=threads)
        rng = np.random.default_rng(11)
        for k in range(5):
            o = np.array([0.05 * k, 0.02 * k, 0.4])
            ends = rng.uniform([-2.0, -2.0, -0.2], [2.0, 2.0, 0.05], size=(1500, 3))
            if squeeze:
                bmap.blocks.state[3] = bmap.blocks.state[2]
            integrate_rays(bmap, model, np.repeat([o], len(ends), axis=0), ends, kind=3,
                           t_ns=[9, 4, 9, 7, 1][k] * 10**9 + k, motion=0.2)
        return layers_of(bmap)

    one = run(1, False)
    assert run(2, True) == one == run(1, True) == run(2, False)
