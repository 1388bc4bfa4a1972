"""map.aig's base layers written a few planes at a time: the same bytes as the whole arrays."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.grid import basemap
from aigtool.grid.basemap import BaseMap
from aigtool.grid.integrate import Integrator, integrate_rays
from aigtool.grid.mapfile import LayerPieces, decode_map, encode_map


@pytest.mark.parametrize("compress", [True, False])
@pytest.mark.parametrize("piece_bytes", [1, 3000, 2**30])
def test_layers_written_in_pieces_give_the_same_bytes(integrator: Integrator, small_grid: Any,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      compress: bool, piece_bytes: int) -> None:
    # 1 byte: one x plane per piece; 3000: a few planes, the last piece shorter; 1 GiB: one.
    monkeypatch.setattr(basemap, "_PIECE_BYTES", piece_bytes)
    bmap = BaseMap(small_grid(), center_m=(0.3, -0.2, 0.0))
    rng = np.random.default_rng(4)
    for k in range(3):
        bmap.move_to((0.3 + 0.07 * k, -0.2, 0.05 * k))
        (xl, xh), (yl, yh), (zl, zh) = bmap.bounds_m()
        ends = np.c_[rng.uniform(xl, xh, 300), rng.uniform(yl, yh, 300), rng.uniform(zl, zh, 300)]
        integrate_rays(bmap, integrator, np.repeat([[0.31, -0.19, 0.2]], 300, axis=0), ends,
                       kind=0, t_ns=(k + 1) * 10**9, motion=0.2)
    layers, meta = bmap.to_layers()
    views = bmap.layer_views()
    n_pieces = [len(list(views[name].pieces())) for name in layers]
    assert max(n_pieces) == (bmap.shape[0] if piece_bytes == 1 else
                             1 if piece_bytes == 2**30 else max(n_pieces))
    assert piece_bytes == 2**30 or min(n_pieces) > 1
    whole = encode_map(layers, meta, compress=compress)
    assert encode_map(views, meta, compress=compress) == whole
    back, _ = decode_map(whole, "x")
    for name, arr in layers.items():
        assert isinstance(views[name], LayerPieces)
        assert np.asarray(views[name]).tobytes() == arr.tobytes() == back[name].tobytes()


def test_base_layers_unrolled_by_several_threads_give_the_same_bytes(
        integrator: Integrator, small_grid: Any, monkeypatch: pytest.MonkeyPatch,
        encode_threads: Any) -> None:
    # the unrolling kernel and zlib run in several threads at once (mapfile._stored_layers)
    from aigtool.grid import mapfile

    monkeypatch.setattr(basemap, "_PIECE_BYTES", 3000)
    bmap = BaseMap(small_grid(), center_m=(0.3, -0.2, 0.0))
    rng = np.random.default_rng(5)
    (xl, xh), (yl, yh), (zl, zh) = bmap.bounds_m()
    ends = np.c_[rng.uniform(xl, xh, 500), rng.uniform(yl, yh, 500), rng.uniform(zl, zh, 500)]
    integrate_rays(bmap, integrator, np.repeat([[0.31, -0.19, 0.2]], 500, axis=0), ends,
                   kind=0, t_ns=10**9, motion=0.2)
    layers, meta = bmap.to_layers()
    whole = encode_map(layers, meta)
    seen = encode_threads(3)
    monkeypatch.setattr(mapfile, "_PARALLEL_MIN_NBYTES", 0)
    assert encode_map(bmap.layer_views(), meta) == whole
    assert len(seen) > 1
