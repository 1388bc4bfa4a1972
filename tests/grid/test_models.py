"""The baseline cell models: analytic answers, step and plane worlds, determinism."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from aigtool.grid import fuzzy
from aigtool.grid.basemap import BaseMap
from aigtool.grid.batches import Batches
from aigtool.grid.elevation import column_elevation
from aigtool.grid.integrate import Integrator
from aigtool.grid.models import (
    BASELINES,
    MODEL_NAMES,
    UnknownModelError,
    make_baseline,
    parse_models,
)
from aigtool.grid.models.kalman import variance_of_confidence
from aigtool.grid.models.logodds import logit

LASER = fuzzy.SENSOR_LASER
_GAINS: list[fuzzy.GainTable] = []


@pytest.fixture(autouse=True)
def _aig_gains(gains: fuzzy.GainTable) -> None:
    """The AIG's gain table for `_run` (the shipped rules)."""
    if not _GAINS:
        _GAINS.append(gains)


def _batches(rays: list[tuple[np.ndarray, np.ndarray]], t0: int = 1_000_000_000,
             dt: int = 2_000_000_000) -> Batches:
    """One ray batch per (origins, ends) pair, `dt` apart (different scans by default)."""
    n = len(rays)
    sizes = np.array([len(e) for _, e in rays], dtype=np.int64)
    stop = np.cumsum(sizes)
    return Batches.of(
        is_foot=np.zeros(n, dtype=np.bool_), ray_start=stop - sizes, ray_stop=stop,
        origins_m=np.concatenate([o for o, _ in rays]),
        ends_m=np.concatenate([e for _, e in rays]),
        soles_m=np.zeros((n, 3)), foot_height_m=np.zeros(n),
        kinds=np.full(n, LASER, dtype=np.int64),
        t_ns=t0 + dt * np.arange(n, dtype=np.int64), motion=np.zeros(n))


def _run(name: str, bmap: BaseMap, b: Batches, model: Any = None) -> np.ndarray:
    if model is None:
        model = Integrator(_GAINS[0]) if name == "aig" else make_baseline(name)
    return model.integrate(bmap.blocks, bmap.window, b)


def _one_ray(z_end: float, x: float = 0.125, y: float = 0.125) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[x, y, 0.15]]), np.array([[x, y, z_end]])


def _cell(bmap: BaseMap, z: float, x: float = 0.125, y: float = 0.125) -> dict[str, Any]:
    r = bmap.resolution_m
    return bmap.cell(math.floor(x / r[0]), math.floor(y / r[1]), math.floor(z / r[2]))


def test_logodds_after_k_hits_and_m_misses(small_grid: Any, gains: fuzzy.GainTable) -> None:
    l_hit, l_miss = logit(0.7), logit(0.4)
    lo, hi = logit(0.1192), logit(0.971)
    for k, m in ((1, 0), (2, 1), (1, 2), (3, 3), (8, 0), (8, 5), (0, 6)):
        bmap = BaseMap(small_grid())
        # k scans ending in the cell at z = -0.055, then m scans passing through it
        rays = [_one_ray(-0.055)] * k + [_one_ray(-0.105)] * m
        _run("logodds", bmap, _batches(rays))
        expected = 0.0
        for step in [l_hit] * k + [l_miss] * m:
            expected = min(max(expected + step, lo), hi)
        c = _cell(bmap, -0.055)
        assert c["count"] == k + m
        assert c["occ"] == pytest.approx(1 / (1 + math.exp(-expected)), abs=2e-6)
        if k + m:
            assert c["cred"] == pytest.approx(expected / (hi if expected >= 0 else lo), abs=2e-5)
    # without clamping the closed form holds: L = k l_hit + m l_miss
    bmap = BaseMap(small_grid())
    _run("logodds", bmap, _batches([_one_ray(-0.055)] * 2 + [_one_ray(-0.105)] * 3))
    assert logit(_cell(bmap, -0.055)["occ"]) == pytest.approx(2 * l_hit + 3 * l_miss, abs=1e-5)


def test_logodds_hit_wins_within_one_scan(small_grid: Any, gains: fuzzy.GainTable) -> None:
    bmap = BaseMap(small_grid())
    o1, e1 = _one_ray(-0.105)  # passes through z = -0.055
    o2, e2 = _one_ray(-0.055)  # ends there
    _run("logodds", bmap, _batches([(np.vstack([o1, o2]), np.vstack([e1, e2]))]))
    assert _cell(bmap, -0.055)["occ"] == pytest.approx(0.7, abs=1e-6)
    assert _cell(bmap, -0.055)["count"] == 1


def test_himm_saturates_at_15_and_decrements_by_one(small_grid: Any,
                                                    gains: fuzzy.GainTable) -> None:
    bmap = BaseMap(small_grid())
    cvs = []
    model = make_baseline("vfh")
    for _ in range(7):
        _run("vfh", bmap, _batches([_one_ray(-0.055)]), model)
        cvs.append(round(_cell(bmap, -0.055)["cred"] * 15))
    assert cvs == [3, 6, 9, 12, 15, 15, 15]
    for expected in (14, 13, 12):
        _run("vfh", bmap, _batches([_one_ray(-0.105)]), model)
        c = _cell(bmap, -0.055)
        assert round(c["cred"] * 15) == expected
        assert c["occ"] == pytest.approx(0.5 + expected / 30, abs=1e-6)
    for _ in range(20):
        _run("vfh", bmap, _batches([_one_ray(-0.105)]), model)
    assert _cell(bmap, -0.055)["cred"] == 0.0  # clamped at CV_min = 0
    # a single hit is a surface (one net hit), but not a classified one (cred 0.2 < 0.25)
    bmap = BaseMap(small_grid())
    _run("vfh", bmap, _batches([_one_ray(-0.055)]))
    assert _cell(bmap, -0.055)["occ"] >= model.occ_min
    assert _cell(bmap, -0.055)["cred"] == pytest.approx(0.2)


def _decode(bmap: BaseMap, x: float = 0.125, y: float = 0.125) -> tuple[float, float]:
    """Return the kalman estimate (h, variance) of a column."""
    r = bmap.resolution_m
    gx, gy = math.floor(x / r[0]), math.floor(y / r[1])
    found = []
    for gz in range(bmap.origin_index[2], bmap.origin_index[2] + bmap.shape[2]):
        c = bmap.cell(gx, gy, gz)
        if c["occ"] >= 0.75:
            found.append((gz, c))
    assert len(found) == 1
    gz, c = found[0]
    return (gz + (c["occ"] - 0.75) * 4) * r[2], variance_of_confidence(c["cred"], r[2])


def test_kalman_fuses_two_heights_with_known_variances(small_grid: Any,
                                                       gains: fuzzy.GainTable) -> None:
    model = make_baseline("kalman")
    bmap = BaseMap(small_grid())
    z1, z2 = -0.0513, -0.0447
    # a vertical beam: variance min_radius^2; a 45-degree beam: half of it plus half the lateral
    o2 = np.array([[0.125 - 0.2, 0.125, z2 + 0.2]])
    d = math.sqrt(0.08)
    a = 0.018 ** 2
    b = 0.5 * 0.018 ** 2 + 0.5 * (0.0015 + 0.0006 * d) ** 2
    _run("kalman", bmap, _batches([_one_ray(z1), (o2, np.array([[0.125, 0.125, z2]]))]), model)
    h, var = _decode(bmap)
    assert h == pytest.approx((a * z2 + b * z1) / (a + b), abs=1e-6)
    assert var == pytest.approx(a * b / (a + b), rel=1e-4)


def test_kalman_gate_floor_and_reset(small_grid: Any, gains: fuzzy.GainTable) -> None:
    model = make_baseline("kalman")
    bmap = BaseMap(small_grid())
    # many vertical measurements of one height drive the variance to the floor 0.003^2
    _run("kalman", bmap, _batches([_one_ray(-0.0505)] * 40), model)
    h, var = _decode(bmap)
    assert h == pytest.approx(-0.0505, abs=1e-6)
    assert var == pytest.approx(0.003 ** 2, rel=1e-4)
    # a point 10 sigma higher in a later scan is rejected; the variance grows by 0.003^2
    _run("kalman", bmap, _batches([_one_ray(-0.0205)], t0=200_000_000_000), model)
    h2, var2 = _decode(bmap)
    assert h2 == pytest.approx(h, abs=1e-6)
    assert var2 == pytest.approx(2 * 0.003 ** 2, rel=1e-3)
    # a point 10 cm higher stays outside the gate until the variance passes 0.03^2 (after
    # about 100 rejections): then the column is reset and the next point starts afresh
    high = -0.0505 + 0.1
    _run("kalman", bmap, _batches([_one_ray(high)] * 97, t0=300_000_000_000), model)
    assert _decode(bmap)[0] == pytest.approx(h, abs=1e-6)
    _run("kalman", bmap, _batches([_one_ray(high)] * 5, t0=600_000_000_000), model)
    h3, var3 = _decode(bmap)
    assert h3 == pytest.approx(high, abs=1e-6)
    assert var3 > 0.003 ** 2 * 10


def _world(step: bool, n_scans: int, seed: int) -> Batches:
    """Scans from above over a plane at z = 0.003 (and a 10 cm step for x > 0)."""
    rng = np.random.default_rng(seed)
    rays = []
    for _ in range(n_scans):
        xy = rng.uniform(-0.3, 0.3, (400, 2))
        z = np.where((xy[:, 0] > 0) & step, 0.103, 0.003) + rng.normal(0, 0.001, 400)
        ends = np.column_stack([xy, z])
        rays.append((np.repeat([[0.0, 0.0, 0.4]], 400, 0), ends))
    return _batches(rays, dt=100_000_000)


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("step", [False, True])
def test_every_model_gives_the_right_elevation(name: str, step: bool, small_grid: Any,
                                               gains: fuzzy.GainTable) -> None:
    grid = small_grid(height_below_m=0.2)
    bmap = BaseMap(grid, center_m=(0.0, 0.0, 0.1))
    model = None if name == "aig" else make_baseline(name)
    _run(name, bmap, _world(step, 12, seed=3), model)
    occ_min = grid.occ_min if model is None or model.occ_min is None else model.occ_min
    ox, oy, _ = bmap.origin_index
    col = column_elevation(bmap, ox, oy, bmap.shape[0], bmap.shape[1], occ_min=occ_min)
    r = bmap.resolution_m[0]
    cx = (ox + np.arange(bmap.shape[0]) + 0.5) * r
    cy = (oy + np.arange(bmap.shape[1]) + 0.5) * r
    inside = (np.abs(cx)[:, None] < 0.27) & (np.abs(cy)[None, :] < 0.27) \
        & (np.abs(cx)[:, None] > 0.03)
    truth = np.where(cx[:, None] > 0, 0.105 if step else 0.005, 0.005) + 0 * cy[None, :]
    classified = np.isfinite(col.elevation_m) & (col.credibility >= grid.cred_min) & inside
    assert classified.sum() >= 0.8 * inside.sum(), name
    np.testing.assert_allclose(col.elevation_m[classified], truth[classified], atol=1e-9)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_every_model_is_deterministic(name: str, small_grid: Any,
                                      gains: fuzzy.GainTable) -> None:
    out = []
    for _ in range(2):
        bmap = BaseMap(small_grid(height_below_m=0.2), center_m=(0.0, 0.0, 0.1))
        stats = _run(name, bmap, _world(True, 4, seed=5))
        out.append((bmap.cells.tobytes(), stats.tobytes()))
    assert out[0] == out[1]


def test_model_names() -> None:
    assert parse_models("kalman, aig,kalman") == ("kalman", "aig")
    for bad in ("", " , ", "aig,nope"):
        with pytest.raises(UnknownModelError):
            parse_models(bad)
    with pytest.raises(UnknownModelError, match="unknown model 'octo'"):
        make_baseline("octo")
    for name in BASELINES:
        m = make_baseline(name)
        assert m.name == name and isinstance(m.params(), dict)
