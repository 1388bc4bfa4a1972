"""The tiled global map: merge rule, rasters, combined view, sorted tiles, layers round trip."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.errors import MapFileError
from aigtool.grid.basemap import BaseMap
from aigtool.grid.cells import T_NEVER_NS
from aigtool.grid.globalmap import GlobalMap, combined_raster
from aigtool.grid.integrate import integrate_rays


def block(value: float, shape: tuple[int, int] = (3, 2)) -> np.ndarray:
    return np.full(shape, value)


def test_defined_value_replaces_and_undefined_never_erases() -> None:
    g = GlobalMap(0.05, 8)
    assert g.merge(-2, 5, block(0.30), block(0.4), 100) == 6
    elev = block(np.nan)
    elev[0, 0] = 0.10
    assert g.merge(-2, 5, elev, block(0.9), 200) == 1
    r = g.raster(-2, 5, 3, 2)
    assert r.elevation_m[0, 0] == pytest.approx(0.10) and r.credibility[0, 0] == pytest.approx(0.9)
    assert r.t_ns[0, 0] == 200
    np.testing.assert_allclose(r.elevation_m.ravel()[1:], 0.30)
    np.testing.assert_allclose(r.credibility.ravel()[1:], 0.4)
    assert (r.t_ns.ravel()[1:] == 100).all()
    # A defined value replaces whatever the times: the projection order is the time order.
    g.merge(-2, 5, block(0.2), block(0.1), 50)
    np.testing.assert_allclose(g.raster(-2, 5, 3, 2).elevation_m, 0.2)


def test_tiles_are_created_lazily_and_iterated_sorted() -> None:
    g = GlobalMap(0.05, 4)
    assert g.merge(0, 0, block(np.nan, (10, 10)), block(0.0, (10, 10)), 1) == 0
    assert g.n_tiles == 0
    for gx, gy in ((9, -3), (-5, 2), (0, 0), (-5, -7)):
        g.merge(gx, gy, block(1.0, (1, 1)), block(1.0, (1, 1)), 1)
    keys = [k for k, *_ in g.tiles()]
    assert keys == sorted(keys) == [(-2, -2), (-2, 0), (0, 0), (2, -1)]


def test_raster_spans_tiles_and_missing_tiles_are_unknown() -> None:
    g = GlobalMap(0.05, 4)
    rng = np.random.default_rng(3)
    e = rng.uniform(0, 1, (9, 7))
    c = rng.uniform(0, 1, (9, 7))
    e[2, 3] = np.nan
    g.merge(-3, -6, e, c, 7)
    r = g.raster(-5, -8, 13, 11)
    np.testing.assert_array_equal(r.elevation_m[2:11, 2:9], e.astype(np.float32))
    c_exp = c.astype(np.float32)
    c_exp[2, 3] = 0.0
    np.testing.assert_array_equal(r.credibility[2:11, 2:9], c_exp)
    assert np.isnan(r.elevation_m[:2]).all() and (r.t_ns[:2] == T_NEVER_NS).all()
    assert g.defined_bounds() == (-3, -6, 6, 1)


def test_layers_round_trip_and_errors() -> None:
    g = GlobalMap(0.05, 4)
    g.merge(-3, 1, block(0.5, (6, 5)), block(0.25, (6, 5)), 11)
    layers, meta = g.to_layers()
    assert layers["global/tile_index"].tolist() == sorted(layers["global/tile_index"].tolist())
    h = GlobalMap.from_layers(layers, meta)
    l2, m2 = h.to_layers()
    assert m2 == meta and layers.keys() == l2.keys()
    for k in layers:
        np.testing.assert_array_equal(layers[k], l2[k])
    empty_layers, empty_meta = GlobalMap(0.05, 4).to_layers()
    assert GlobalMap.from_layers(empty_layers, empty_meta).n_tiles == 0
    broken = dict(layers)
    del broken["global/t_ns"]
    with pytest.raises(MapFileError, match=r"x\.aig: layer 'global/t_ns' missing"):
        GlobalMap.from_layers(broken, meta, source="x.aig")
    with pytest.raises(MapFileError, match="x.aig: expected meta 'global'"):
        GlobalMap.from_layers(layers, {}, source="x.aig")
    bad = dict(layers, **{"global/elevation_m": layers["global/elevation_m"][:, :2]})
    with pytest.raises(MapFileError, match="expected shape"):
        GlobalMap.from_layers(bad, meta, source="x.aig")


def test_combined_raster_freshest_wins_without_modifying(integrator: Any, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    g = bmap.global_map
    # Old global values over the whole window and beyond it.
    g.merge(-12, -10, block(0.01, (24, 20)), block(0.3, (24, 20)), 5)
    # The base map sees a surface at 5.5 cm in column (0, 0) at t = 10 (newer).
    top, surface = np.array([[0.012, 0.013, 0.15]]), np.array([[0.012, 0.013, 0.0555]])
    integrate_rays(bmap, integrator, np.repeat(top, 3, axis=0), np.repeat(surface, 3, axis=0),
                   kind=0,
                        t_ns=10, motion=0.0)
    for k in range(1, 4):
        integrate_rays(bmap, integrator, top, surface, kind=0, t_ns=10 + k * 10**8, motion=0.0)
    before = {k: v.copy() for k, v in g.to_layers()[0].items()}
    occ_before = bmap.occ.copy()
    r = combined_raster(g, bmap)
    assert (r.gx0, r.gy0) == (-12, -10) and r.elevation_m.shape == (24, 20)
    assert r.elevation_m[12, 10] == pytest.approx(0.055)  # column (0, 0): base map, newer
    assert r.t_ns[12, 10] == 10 + 3 * 10**8
    # Column (1, 0) is undefined in the base map: the global value shows through.
    assert r.elevation_m[13, 10] == pytest.approx(0.01)
    after = g.to_layers()[0]
    for name in before:
        np.testing.assert_array_equal(before[name], after[name])
    np.testing.assert_array_equal(occ_before, bmap.occ)
    # An older base-map value loses against a newer global one.
    g.merge(0, 0, block(0.2, (1, 1)), block(0.5, (1, 1)), 10**10)
    assert combined_raster(g, bmap).elevation_m[12, 10] == pytest.approx(0.2)


def test_combined_raster_of_nothing_is_empty() -> None:
    r = combined_raster(GlobalMap(0.05))
    assert r.elevation_m.shape == (0, 0)


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="resolution_m"):
        GlobalMap(0.0)
    g = GlobalMap(0.05)
    with pytest.raises(ValueError, match="2D"):
        g.merge(0, 0, np.zeros(3), np.zeros(3), 0)
    with pytest.raises(TypeError, match="gx0 must be an int"):
        g.raster(0.5, 0, 1, 1)  # type: ignore[arg-type]
