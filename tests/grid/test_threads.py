"""The grid's update on one thread and on several: the same bytes, and when it splits."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.errors import ConfigError
from aigtool.grid import integrate
from aigtool.grid.basemap import BaseMap
from aigtool.grid.cells import SENSOR_FOOT, SENSOR_LASER, SENSOR_SCANNER
from aigtool.grid.integrate import Integrator, grid_threads, integrate_batches

NAMES = ("occ", "cred", "count", "t_last_ns", "sensor_mask")


def scans(rng: np.random.Generator, n_scans: int, n_rays: int) -> list[tuple[Any, Any]]:
    """Return scans of long rays from a moving origin: thousands of cells per batch."""
    out = []
    for k in range(n_scans):
        o = np.array([0.05 * k, 0.02 * k, 0.9])
        ends = rng.uniform([-3.0, -3.0, -0.3], [3.0, 3.0, 0.1], size=(n_rays, 3)) + o * [1, 1, 0]
        out.append((o, ends))
    return out


def run(grid: Any, gains: Any, threads: int, batches: list[dict[str, Any]]
        ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    bmap = BaseMap(grid, center_m=(0.0, 0.0, 0.0))
    model = Integrator(gains, threads=threads)
    stats = []
    for b in batches:
        stats.append(integrate_batches(bmap, model, **b))
    return {n: bmap.window_array(n) for n in NAMES}, np.concatenate(stats)


def as_batches(rng: np.random.Generator) -> list[dict[str, Any]]:
    """Return calls of integrate_batches: big scans alone, and big, small and foot batches mixed."""
    calls = []
    for k, (o, e) in enumerate(scans(rng, 4, 1500)):
        calls.append(dict(is_foot=[False], ray_start=[0], ray_stop=[len(e)], origins_m=e * 0 + o,
                          ends_m=e, soles_m=np.zeros((1, 3)), foot_height_m=[0.0],
                          kinds=[SENSOR_SCANNER], t_ns=[(k + 1) * 10**8], motion=[0.3]))
    # One call: small laser batch, a big scan, a foot, a big scan, small batches.
    (o1, e1), (o2, e2) = scans(rng, 2, 1200)
    small = rng.uniform([-1, -1, -0.2], [1, 1, 0.2], size=(30, 3))
    ends = np.concatenate([small[:10], e1, e2, small[10:]])
    origins = np.concatenate([np.tile(o1, (10 + len(e1), 1)), np.tile(o2, (len(e2) + 20, 1))])
    s1, s2 = 10 + len(e1), 10 + len(e1) + len(e2)
    calls.append(dict(
        is_foot=[False, False, True, False, False, False],
        ray_start=[0, 10, 0, s1, s2, s2 + 10], ray_stop=[10, s1, 0, s2, s2 + 10, s2 + 20],
        origins_m=origins, ends_m=ends,
        soles_m=np.array([[0, 0, 0], [0, 0, 0], [0.3, 0.2, -0.05], [0, 0, 0], [0, 0, 0],
                          [0, 0, 0]], dtype=float),
        foot_height_m=[0, 0, 0.12, 0, 0, 0],
        kinds=[SENSOR_LASER, SENSOR_SCANNER, SENSOR_FOOT, SENSOR_SCANNER, SENSOR_LASER,
               SENSOR_LASER],
        t_ns=[6 * 10**8 + d for d in range(6)], motion=[0.1, 0.1, 0.0, 0.2, 0.2, 0.9]))
    return calls


@pytest.mark.parametrize("resolution_z_m", [0.05, 0.01])
def test_one_and_several_threads_give_the_same_bytes(gains: Any, small_grid: Any,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     resolution_z_m: float) -> None:
    grid = small_grid(size_xy_m=8.0, height_span_m=1.6, height_below_m=0.6,
                      resolution_z_m=resolution_z_m)
    calls = as_batches(np.random.default_rng(7))
    ranges: list[tuple[int, int]] = []
    compute = integrate._compute_kernel

    def counting(*args: Any) -> Any:
        ranges.append((args[3], args[4]))
        return compute(*args)

    monkeypatch.setattr(integrate, "_compute_kernel", counting)
    one, one_stats = run(grid, gains, 1, calls)
    assert ranges == []  # one thread: every batch in the one-call loop
    for threads in (2, 3):
        got, stats = run(grid, gains, threads, calls)
        np.testing.assert_array_equal(stats, one_stats)
        for n in NAMES:
            assert got[n].tobytes() == one[n].tobytes(), (threads, n)
    # The big scans were split (each range at least half the threshold), the small ones not.
    assert len(ranges) == 6 * 2 + 6 * 3
    assert min(b - a for a, b in ranges) >= integrate.PARALLEL_MIN_CELLS // 2
    assert one["count"].max() >= 4  # the scans overlap: eq. 3 and the meta matter


def test_a_batch_below_the_threshold_stays_on_one_thread(gains: Any, small_grid: Any,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setattr(integrate, "_compute_kernel", lambda *a: calls.append(a))
    bmap = BaseMap(small_grid(), center_m=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(3)
    e = rng.uniform([-0.4, -0.4, -0.2], [0.4, 0.4, 0.1], size=(integrate.PARALLEL_MIN_RAYS - 1, 3))
    integrate.integrate_rays(bmap, Integrator(gains, threads=2), (0.0, 0.0, 0.15), e,
                             kind=SENSOR_LASER, t_ns=1, motion=0.0)
    assert calls == []


def test_the_thread_count_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(integrate.THREADS_ENV, "1")
    assert grid_threads() == 1
    monkeypatch.setenv(integrate.THREADS_ENV, " 3 ")
    assert grid_threads() == 3
    monkeypatch.delenv(integrate.THREADS_ENV)
    assert grid_threads() == 1
    for bad in ("0", "two", "65"):
        with pytest.raises(ConfigError, match=f"^{integrate.THREADS_ENV} must be an integer "
                                             f"from 1 to 64, got '{bad}'$"):
            grid_threads(bad)
