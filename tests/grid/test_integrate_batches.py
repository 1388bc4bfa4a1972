"""integrate_batches: many batches in one compiled call equal one call per batch."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.grid import fuzzy
from aigtool.grid.basemap import BaseMap
from aigtool.grid.integrate import Integrator, integrate_batches, integrate_foot, integrate_rays


def _random_batches(seed: int, n: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = 1_000_000_000 + i * 7_000_000
        motion = float(rng.random())
        if rng.random() < 0.4:
            sole = np.array([rng.uniform(-0.45, 0.45), rng.uniform(-0.45, 0.45),
                             rng.uniform(-0.2, 0.0)])
            out.append(("foot", sole, 0.03, t, motion))
        else:
            k = int(rng.integers(1, 6))
            origin = np.array([0.0, 0.0, 0.15])
            ends = np.column_stack([rng.uniform(-0.6, 0.6, k), rng.uniform(-0.6, 0.6, k),
                                    rng.uniform(-0.12, -0.02, k)])
            kind = int(rng.choice([fuzzy.SENSOR_LASER, fuzzy.SENSOR_IR, fuzzy.SENSOR_SCANNER]))
            out.append(("rays", np.repeat(origin[None], k, 0), ends, kind, t, motion))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_many_batches_equal_one_call_each(integrator: Integrator, small_grid: Any,
                                          seed: int) -> None:
    batches = _random_batches(seed, 120)
    one = BaseMap(small_grid())
    per_batch_stats = []
    for b in batches:
        if b[0] == "foot":
            st = integrate_foot(one, integrator, b[1], b[2], t_ns=b[3], motion=b[4])
        else:
            st = integrate_rays(one, integrator, b[1], b[2], kind=b[3], t_ns=b[4], motion=b[5])
        per_batch_stats.append((st.hits, st.free, st.rays_clipped))

    many = BaseMap(small_grid())
    n = len(batches)
    is_foot = np.array([b[0] == "foot" for b in batches])
    start, stop, origins, ends = np.zeros(n, int), np.zeros(n, int), [], []
    soles, heights = np.zeros((n, 3)), np.zeros(n)
    kinds, t_ns, motion = np.zeros(n, int), np.zeros(n, np.int64), np.zeros(n)
    r = 0
    for i, b in enumerate(batches):
        if b[0] == "foot":
            soles[i], heights[i], kinds[i], t_ns[i], motion[i] = (b[1], b[2], fuzzy.SENSOR_FOOT,
                                                                  b[3], b[4])
        else:
            start[i] = r
            r += len(b[2])
            stop[i] = r
            origins.append(b[1])
            ends.append(b[2])
            kinds[i], t_ns[i], motion[i] = b[3], b[4], b[5]
    stats = integrate_batches(many, integrator, is_foot=is_foot, ray_start=start,
                              ray_stop=stop, origins_m=np.concatenate(origins),
                              ends_m=np.concatenate(ends), soles_m=soles, foot_height_m=heights,
                              kinds=kinds, t_ns=t_ns, motion=motion)
    assert [tuple(s) for s in stats.tolist()] == per_batch_stats
    la, _ = one.to_layers()
    lb, _ = many.to_layers()
    for key in la:
        assert np.array_equal(la[key], lb[key]), key
    assert int(stats[:, 0].sum()) > 0 and int(stats[:, 1].sum()) > 0


def test_bad_arguments_are_value_errors(integrator: Integrator, small_grid: Any) -> None:
    bmap = BaseMap(small_grid())
    ok = dict(is_foot=[False], ray_start=[0], ray_stop=[1], origins_m=[[0, 0, 0.1]],
              ends_m=[[0.1, 0, -0.05]], soles_m=[[0, 0, 0]], foot_height_m=[0.0], kinds=[0],
              t_ns=[1], motion=[0.5])
    integrate_batches(bmap, integrator, **ok)
    for key, bad, msg in (("ray_stop", [2], "ray_start/ray_stop must index"),
                          ("kinds", [9], "kinds must be in"),
                          ("motion", [1.5], "motion must be in"),
                          ("t_ns", [1, 2], r"t_ns must have shape \(1,\)"),
                          ("ends_m", [[np.nan, 0, 0]], "must be finite")):
        with pytest.raises(ValueError, match=msg):
            integrate_batches(bmap, integrator, **{**ok, key: bad})
