"""Block-sparse storage of the base map: same bits whatever the block shape, first-touch
allocation, freeing on scroll, the links eq. 3 crosses blocks through."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.grid.basemap import BaseMap
from aigtool.grid.blocks import BlockStore, block_shape
from aigtool.grid.cells import CELL_LAYERS, FRESH_CELL
from aigtool.grid.integrate import Integrator, integrate_foot, integrate_rays
from aigtool.grid.models import make_baseline

NAMES = [n for n, _, _ in CELL_LAYERS]


def with_blocks(bmap: BaseMap, max_block: tuple[int, int, int]) -> BaseMap:
    bmap.blocks = BlockStore(bmap.shape, max_block)
    return bmap


def check_links(st: BlockStore) -> None:
    """Every allocated block names its table entry and its six neighbours' pool blocks."""
    nbx, nby, nbz = st.nblocks
    in_use = 0
    for t in range(st.n_table):
        p = int(st.table[t])
        if p == 0:
            continue
        in_use += 1
        assert st.links[p, 6] == t
        kx, ky, kz = t // (nby * nbz), (t // nbz) % nby, t % nbz
        for d, (jx, jy, jz) in enumerate([(kx - 1, ky, kz), (kx + 1, ky, kz), (kx, ky - 1, kz),
                                          (kx, ky + 1, kz), (kx, ky, kz - 1), (kx, ky, kz + 1)]):
            assert st.links[p, d] == st.table[((jx % nbx) * nby + jy % nby) * nbz + jz % nbz]
    assert in_use == st.blocks_in_use
    assert st.cells[: st.block_cells].tobytes() == np.full(st.block_cells, FRESH_CELL).tobytes()


def walk(bmap: BaseMap, model: Any, seed: int) -> list[bytes]:
    """Scans from a moving sensor, feet, and scrolls; return the window layers' bytes."""
    rng = np.random.default_rng(seed)
    for k in range(12):
        c = np.array([0.03 * k, -0.02 * k, 0.04 * (k % 3)])
        bmap.move_to(c)
        (xl, xh), (yl, yh), (zl, zh) = bmap.bounds_m()
        ends = np.c_[rng.uniform(xl - 0.2, xh + 0.2, 150), rng.uniform(yl - 0.2, yh + 0.2, 150),
                     rng.uniform(zl - 0.1, zh + 0.1, 150)]
        integrate_rays(bmap, model, np.repeat([c + [0.011, 0.013, 0.2]], 150, axis=0), ends,
                       kind=k % 4, t_ns=(k + 1) * 10**8, motion=0.3)
        integrate_foot(bmap, model, c + [0.1, 0.0, -0.2], 0.03, t_ns=(k + 1) * 10**8 + 1,
                       motion=0.0)
        check_links(bmap.blocks)
    return [bmap.window_array(n).tobytes() for n in NAMES]


@pytest.mark.parametrize("model_name", ["aig", "logodds", "vfh", "kalman", "constant"])
def test_every_block_shape_gives_the_same_bits(integrator: Integrator, small_grid: Any,
                                               model_name: str) -> None:
    # 20 x 20 x 50 slots: blocks of 1, 2 or 4 cells in x, y and 1 or 2 in z, so eq. 3's
    # neighbours lie in the same block, across a face, or across the ring's seam.
    def model() -> Any:
        return integrator if model_name == "aig" else make_baseline(model_name)

    runs = {mb: walk(with_blocks(BaseMap(small_grid()), mb), model(), 7)
            for mb in [(1, 1, 1), (2, 2, 2), (4, 4, 1), (8, 8, 8)]}
    first = runs[(1, 1, 1)]
    assert np.count_nonzero(np.frombuffer(first[NAMES.index("count")], np.uint16)) > 100
    for mb, layers in runs.items():
        assert layers == first, mb


def test_blocks_are_allocated_on_first_touch_and_freed_when_they_leave(
        integrator: Integrator, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())  # 20 x 20 x 50 slots in blocks of 4 x 4 x 2
    st = bmap.blocks
    assert st.block == (4, 4, 2) and st.nblocks == (5, 5, 25) and st.blocks_in_use == 0
    # one vertical ray inside one column of blocks: 10 cells, z cells 5..14
    integrate_rays(bmap, integrator, [[0.012, 0.013, 0.1555]], [[0.012, 0.013, 0.0555]],
                   kind=0, t_ns=1, motion=0.0)
    assert st.blocks_in_use == 6 == st.high_water  # z slots 5..14: z blocks 2..7
    assert st.observed_cells() == 10
    bmap.move_to((0.05, 0.0, 0.0))  # one column plane leaves: the blocks keep other cells
    assert st.blocks_in_use == 6
    bmap.move_to((5.0, 5.0, 0.0))  # everything leaves
    assert st.blocks_in_use == 0 and st.high_water == 6 and not st.table.any()
    integrate_rays(bmap, integrator, [[5.012, 5.013, 0.1555]], [[5.012, 5.013, 0.0555]],
                   kind=0, t_ns=2, motion=0.0)
    assert st.blocks_in_use == 6 == st.high_water  # the freed blocks are used again
    check_links(st)


def test_edit_and_layers_allocate_only_blocks_that_are_not_fresh(small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    bmap.move_to((0.37, -0.61, 0.0))
    with bmap.edit() as c:
        c["occ"][3, 4, 5] = 0.9
        c["t_last_ns"][19, 0, 49] = 7
    assert bmap.blocks.blocks_in_use == 2
    layers, meta = bmap.to_layers()
    again = BaseMap.from_layers(layers, meta)
    assert again.blocks.blocks_in_use == 2
    assert again.cells.tobytes() == bmap.cells.tobytes()
    with bmap.edit() as c:
        c["occ"][3, 4, 5] = 0.5  # fresh again: its block goes back to the free list
    assert bmap.blocks.blocks_in_use == 1
    check_links(bmap.blocks)
    with pytest.raises(ValueError, match="read-only"):
        bmap.occ[0, 0, 0] = 1.0


def test_block_sides_are_powers_of_two_that_divide_the_window() -> None:
    assert block_shape((160, 160, 200)) == (16, 16, 8)
    assert block_shape((160, 160, 200), (8, 8, 8)) == (8, 8, 8)
    assert block_shape((20, 20, 50)) == (4, 4, 2)
    assert block_shape((400, 400, 200), (16, 16, 16)) == (16, 16, 8)
    assert block_shape((7, 9, 12)) == (1, 1, 4)
