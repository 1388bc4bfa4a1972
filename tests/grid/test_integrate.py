"""Batch integration: eq. 1-3 against a plain-Python reference, the batch rule, meta, feet."""

from __future__ import annotations

import json
import types
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.grid import blocks, integrate, raycast
from aigtool.grid.basemap import BaseMap
from aigtool.grid.batches import Batches
from aigtool.grid.blocks import BlockStore
from aigtool.grid.cells import SENSOR_FOOT, SENSOR_IR, SENSOR_LASER, SENSOR_SCANNER, Window
from aigtool.grid.integrate import Integrator, integrate_foot, integrate_rays
from aigtool.grid.model import CellModel
from aigtool.grid.raycast import ray_cells
from aigtool.grid.reference import batch_observations, reference_update

NAMES = ("occ", "cred", "count", "t_last_ns", "sensor_mask")


def window_state(bmap: BaseMap) -> dict[str, np.ndarray]:
    return {n: bmap.window_array(n) for n in NAMES}


def random_rays(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    origins = rng.uniform([-0.4, -0.4, 0.05], [0.4, 0.4, 0.19], size=(n, 3))
    ends = rng.uniform([-0.6, -0.6, -0.32], [0.6, 0.6, 0.22], size=(n, 3))
    return origins, ends


def prefill(bmap: BaseMap, rng: np.random.Generator) -> None:
    """Give every cell a random but valid history, so eq. 3 and the meta inputs matter."""
    with bmap.edit() as c:
        c["occ"] = rng.uniform(0, 1, bmap.shape)
        c["cred"] = rng.uniform(0, 1, bmap.shape)
        c["count"] = rng.integers(0, 20, bmap.shape)
        c["t_last_ns"] = rng.integers(0, 5_000_000_000, bmap.shape)
        c["sensor_mask"] = rng.integers(1, 16, bmap.shape)
        fresh = c["count"] == 0
        c["t_last_ns"][fresh] = np.iinfo(np.int64).min
        c["sensor_mask"][fresh] = 0


@pytest.mark.parametrize("seed,kind,motion", [(1, SENSOR_LASER, 0.0), (2, SENSOR_IR, 0.4),
                                              (3, SENSOR_SCANNER, 1.0)])
def test_batch_matches_the_cell_by_cell_reference(gains: Any, integrator: Any, small_grid: Any,
                                                  seed: int, kind: int, motion: float) -> None:
    rng = np.random.default_rng(seed)
    bmap = BaseMap(small_grid(), center_m=(0.013, -0.021, 0.0))
    prefill(bmap, rng)
    origins, ends = random_rays(rng, 40)
    before = window_state(bmap)
    obs = batch_observations(bmap.window, origins, ends)
    t_ns = 6_000_000_000
    st_ = integrate_rays(bmap, integrator, origins, ends, kind=kind, t_ns=t_ns, motion=motion)
    expect = reference_update(before, bmap.origin_index, obs, kind, t_ns, motion, gains)
    got = window_state(bmap)
    assert st_.cells_updated == len(obs)
    assert st_.hits == sum(obs.values())
    assert st_.free == len(obs) - st_.hits
    for name in ("count", "t_last_ns", "sensor_mask"):
        np.testing.assert_array_equal(got[name], expect[name], err_msg=name)
    np.testing.assert_allclose(got["occ"], expect["occ"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(got["cred"], expect["cred"], atol=1e-6, rtol=0)
    changed = got["count"] != before["count"]
    assert changed.sum() == len(obs)


def test_hit_wins_over_pass_through_in_either_order(integrator: Any, small_grid: Any) -> None:
    # Ray A ends in cell C; ray B passes through C and ends further down.
    a = (np.array([0.012, 0.013, 0.15]), np.array([0.012, 0.013, 0.0555]))
    b = (np.array([0.012, 0.013, 0.15]), np.array([0.012, 0.013, -0.1455]))
    c = (0, 0, 5)
    results = []
    for order in ((a, b), (b, a)):
        bmap = BaseMap(small_grid())
        st_ = integrate_rays(bmap, integrator, np.array([r[0] for r in order]),
                             np.array([r[1] for r in order]), kind=SENSOR_LASER, t_ns=1,
                             motion=0.0)
        assert st_.hits == 2
        results.append(bmap.cell(*c))
    assert results[0] == results[1]
    assert results[0]["occ"] > 0.5  # obs = 1: occupancy rose from its initial 0.5
    # Passing through C alone lowers it: the test above could fail.
    bmap = BaseMap(small_grid())
    integrate_rays(bmap, integrator, b[0][None], b[1][None], kind=SENSOR_LASER, t_ns=1, motion=0.0)
    assert bmap.cell(*c)["occ"] < 0.5


def test_neighbourhood_reads_the_state_before_the_batch(integrator: Any, small_grid: Any) -> None:
    # Two vertical rays ending in face-adjacent cells P = (0, 0, 5) and Q = (1, 0, 5). P is
    # credibly empty, Q occupied with a mixed neighbourhood (two occupied, three empty
    # neighbours: there the gains depend on n). In one batch each must see the other's OLD
    # value, exactly as if it had been the only ray.
    p_cell, q_cell = (0, 0, 5), (1, 0, 5)
    q_neighbours = [((2, 0, 5), 0.95), ((1, 1, 5), 0.95), ((1, -1, 5), 0.05), ((1, 0, 6), 0.05),
                    ((1, 0, 4), 0.05)]

    def fresh() -> BaseMap:
        bmap = BaseMap(small_grid())
        for (gx, gy, gz), occ in [(p_cell, 0.05), (q_cell, 0.95), *q_neighbours]:
            s = bmap.slot(gx, gy, gz)
            with bmap.edit() as c:
                c["occ"][s], c["cred"][s], c["count"][s] = occ, 0.9, 7
                c["t_last_ns"][s], c["sensor_mask"][s] = 0, 1
        return bmap

    def ray(x: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([[x, 0.013, 0.15]]), np.array([[x, 0.013, 0.0555]])

    (po, pe), (qo, qe) = ray(0.012), ray(0.062)
    t_ns = 500_000_000
    both = fresh()
    integrate_rays(both, integrator, np.r_[po, qo], np.r_[pe, qe], kind=SENSOR_LASER, t_ns=t_ns,
                   motion=0.0)
    only_p, only_q = fresh(), fresh()
    integrate_rays(only_p, integrator, po, pe, kind=SENSOR_LASER, t_ns=t_ns, motion=0.0)
    integrate_rays(only_q, integrator, qo, qe, kind=SENSOR_LASER, t_ns=t_ns, motion=0.0)
    assert both.cell(*p_cell) == only_p.cell(*p_cell)
    assert both.cell(*q_cell) == only_q.cell(*q_cell)
    # Applied one after the other, Q would see P's new value: a different result.
    seq = fresh()
    integrate_rays(seq, integrator, po, pe, kind=SENSOR_LASER, t_ns=t_ns, motion=0.0)
    integrate_rays(seq, integrator, qo, qe, kind=SENSOR_LASER, t_ns=t_ns, motion=0.0)
    assert seq.cell(*q_cell) != both.cell(*q_cell)


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=0, max_value=2**32 - 1), st.integers(min_value=1, max_value=6),
       st.sampled_from([SENSOR_LASER, SENSOR_IR, SENSOR_SCANNER]),
       st.floats(min_value=0.0, max_value=1.0))
def test_occ_and_cred_stay_in_unit_interval(integrator: Any, small_grid: Any, seed: int,
                                            batches: int, kind: int, motion: float) -> None:
    rng = np.random.default_rng(seed)
    bmap = BaseMap(small_grid())
    for k in range(batches):
        origins, ends = random_rays(rng, int(rng.integers(1, 60)))
        integrate_rays(bmap, integrator, origins, ends, kind=kind,
                       t_ns=int(rng.integers(0, 10**9)) * k, motion=motion)
        integrate_foot(bmap, integrator, rng.uniform([-0.5, -0.5, -0.3], [0.5, 0.5, 0.2]), 0.03,
                       t_ns=k * 10**9 + 1, motion=motion)
    for a in (bmap.occ, bmap.cred):
        assert np.isfinite(a).all()
        assert a.min() >= 0.0 and a.max() <= 1.0
    assert not bmap.blocks.mark.any()  # the batch marks are clean between batches


def test_meta_count_time_mask_and_saturation(integrator: Any, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    o, e = np.array([[0.012, 0.013, 0.1555]]), np.array([[0.012, 0.013, 0.0555]])
    integrate_rays(bmap, integrator, o, e, kind=SENSOR_LASER, t_ns=10, motion=0.0)
    integrate_rays(bmap, integrator, o, e, kind=SENSOR_IR, t_ns=20, motion=0.0)
    hit = bmap.cell(0, 0, 5)
    assert hit["count"] == 2 and hit["t_last_ns"] == 20 and hit["sensor_mask"] == 0b11
    free = bmap.cell(0, 0, 10)
    assert free["count"] == 2 and free["occ"] < 0.5
    assert bmap.cell(0, 0, 15)["count"] == 0  # the origin's own cell is not observed
    assert bmap.cell(0, 0, 4)["count"] == 0  # nothing behind the hit
    s = bmap.slot(0, 0, 5)
    with bmap.edit() as c:
        c["count"][s] = 65535
    integrate_rays(bmap, integrator, o, e, kind=SENSOR_LASER, t_ns=30, motion=0.0)
    assert bmap.cell(0, 0, 5)["count"] == 65535


def test_batch_stats_count_distinct_cells_and_clipped_rays(integrator: Any,
                                                           small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    o = np.array([[0.012, 0.013, 0.1555]] * 3 + [[0.012, 0.013, 0.1555]])
    e = np.array([[0.012, 0.013, 0.0555]] * 3 + [[3.0, 0.013, 0.0555]])  # last one leaves
    st_ = integrate_rays(bmap, integrator, o, e, kind=SENSOR_LASER, t_ns=1, motion=0.0)
    assert st_.hits == 1
    assert st_.rays_clipped == 1
    assert st_.cells_updated == st_.hits + st_.free
    # 9 free cells of the vertical rays + the slanted ray's free cells, each counted once.
    rc = ray_cells(o[3], e[3], bmap.resolution_m, bmap.origin_index, bmap.shape)
    vertical = {(0, 0, z) for z in range(6, 15)}
    assert st_.free == len(vertical | {tuple(c) for c in rc.cells.tolist()})


def test_foot_contact_hits_the_sole_and_frees_the_foot(integrator: Any, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    st_ = integrate_foot(bmap, integrator, (0.112, -0.063, 0.0123), 0.03, t_ns=5, motion=0.0)
    assert (st_.hits, st_.free, st_.rays_clipped) == (1, 3, 0)
    sole = bmap.cell(2, -2, 1)
    assert sole["occ"] > 0.5 and sole["sensor_mask"] == 1 << SENSOR_FOOT
    for gz in (2, 3, 4):  # 1.23 cm + 3 cm reaches into the cell 4.00-5.00 cm
        c = bmap.cell(2, -2, gz)
        assert c["occ"] < 0.5 and c["count"] == 1
    assert bmap.cell(2, -2, 5)["count"] == 0
    outside = integrate_foot(bmap, integrator, (5.0, 0.0, 0.0), 0.03, t_ns=6, motion=0.0)
    assert (outside.cells_updated, outside.rays_clipped) == (0, 1)


def test_invalid_arguments_raise(integrator: Any, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    o, e = np.zeros((2, 3)), np.ones((2, 3))
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        integrate_rays(bmap, integrator, o, np.ones((3, 3)), kind=0, t_ns=0, motion=0.0)
    with pytest.raises(ValueError, match="kind must be in"):
        integrate_rays(bmap, integrator, o, e, kind=7, t_ns=0, motion=0.0)
    with pytest.raises(ValueError, match="motion must be in"):
        integrate_rays(bmap, integrator, o, e, kind=0, t_ns=0, motion=1.5)
    with pytest.raises(TypeError, match="t_ns must be an int"):
        integrate_rays(bmap, integrator, o, e, kind=0, t_ns=1.5,  # type: ignore[arg-type]
                       motion=0.0)
    with pytest.raises(ValueError, match="finite"):
        integrate_rays(bmap, integrator, o, np.full((2, 3), np.nan), kind=0, t_ns=0, motion=0.0)
    with pytest.raises(ValueError, match="within"):
        integrate_rays(bmap, integrator, o, np.full((2, 3), 1e300), kind=0, t_ns=0, motion=0.0)
    with pytest.raises(ValueError, match="foot_height_m"):
        integrate_foot(bmap, integrator, (0, 0, 0), -0.01, t_ns=0, motion=0.0)
    with pytest.raises(ValueError, match="position must be"):
        bmap.move_to((0.0, np.inf, 0.0))


def test_single_origin_broadcasts_over_the_rays(integrator: Any, small_grid: Any) -> None:
    a, b = BaseMap(small_grid()), BaseMap(small_grid())
    ends = np.array([[0.1, 0.2, -0.1], [-0.3, 0.1, 0.0]])
    integrate_rays(a, integrator, (0.01, 0.02, 0.15), ends, kind=0, t_ns=3, motion=0.1)
    integrate_rays(b, integrator, np.array([[0.01, 0.02, 0.15]] * 2), ends, kind=0, t_ns=3,
                   motion=0.1)
    for n in NAMES:
        np.testing.assert_array_equal(getattr(a, n), getattr(b, n))


def test_kernel_cache_key_follows_the_code_it_inlines() -> None:
    # numba keys cache entries on the cached function's own file; the kernels inline code of
    # fuzzy, raycast and blocks, so a digest of that code must be their only closure variable.
    digest = integrate.code_digest(integrate.fuzzy_kernel, raycast, blocks)
    cells = [c.cell_contents for c in integrate._many_kernel.py_func.__closure__]
    assert cells == [digest]

    def module_with(body: str) -> types.ModuleType:
        mod = types.ModuleType("aigtool_digest_probe")
        exec(compile("import numba\n@numba.njit\ndef f(x):\n    return " + body, "probe", "exec"),
             mod.__dict__)
        return mod

    assert integrate.code_digest(module_with("x + 1")) == integrate.code_digest(
        module_with("x + 1"))
    assert integrate.code_digest(module_with("x + 1")) != integrate.code_digest(
        module_with("x + 2"))


class _Saturating:
    """A toy second model through the seam: a cell takes its last observation, fully trusted."""

    name = "toy"

    def params(self) -> dict[str, Any]:
        return {}

    def integrate(self, cells: BlockStore, window: Any, batches: Any) -> np.ndarray:
        stats = np.zeros((len(batches), 3), dtype=np.int64)
        for i in range(len(batches)):
            sl = slice(batches.ray_start[i], batches.ray_stop[i])
            obs = batch_observations(window, batches.origins_m[sl], batches.ends_m[sl])
            for cell, o in obs.items():
                c = cells.record(*(g % n for g, n in zip(cell, window.shape, strict=True)))
                c["occ"], c["cred"], c["count"] = float(o), 1.0, c["count"] + 1
                c["t_last_ns"], c["sensor_mask"] = batches.t_ns[i], 1 << int(batches.kinds[i])
            stats[i, :2] = sum(obs.values()), len(obs) - sum(obs.values())
        return stats


def test_a_second_model_plugs_into_the_same_seam(integrator: Any, small_grid: Any) -> None:
    assert isinstance(integrator, CellModel) and isinstance(_Saturating(), CellModel)
    assert json.loads(json.dumps(integrator.params()))["rules_sha256"] == \
        integrator.gains.rules_sha256
    bmap = BaseMap(small_grid())
    o, e = np.array([[0.012, 0.013, 0.1555]]), np.array([[0.012, 0.013, 0.0555]])
    st_ = integrate_rays(bmap, _Saturating(), o, e, kind=SENSOR_LASER, t_ns=7, motion=0.0)
    assert (st_.hits, st_.free) == (1, 9)
    # Alg. 1 reads the toy model's map like the paper's: the hit cell is the surface.
    col = bmap.elevation(0, 0, 1, 1)
    assert col.elevation_m[0, 0] == pytest.approx(0.055) and col.credibility[0, 0] == 1.0


def test_the_model_checks_the_cells_it_is_handed(integrator: Integrator, small_grid: Any
                                                 ) -> None:
    bmap = BaseMap(small_grid())
    batches = Batches.rays([[0.0, 0.0, 0.1]], [[0.1, 0.0, 0.0]], kind=0, t_ns=1, motion=0.0)
    with pytest.raises(ValueError, match="store has shape"):
        integrator.integrate(bmap.blocks, Window((0, 0, 0), (2, 2, 2), (1.0, 1.0, 1.0)), batches)
    with pytest.raises(AttributeError):  # a dense copy of the cells is no store
        integrator.integrate(bmap.cells, bmap.window, batches)
