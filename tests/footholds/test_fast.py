"""decide_at (one compiled call per lift-off) equals foot_map + decide, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aigtool.config import Config
from aigtool.footholds import decide, foot_map
from aigtool.footholds.decide import Decision
from aigtool.footholds.fast import decide_at
from aigtool.grid.basemap import BaseMap
from aigtool.grid.globalmap import GlobalMap


def _random_map(rng: np.random.Generator, occ_min: float = 0.6) -> tuple[BaseMap, GlobalMap]:
    """Return a 1 x 1 x 0.5 m base map of random surfaces (steps, gaps, ties of cred).

    With `occ_min` at most 0.5 a fresh cell (never measured) counts as occupied.
    """
    grid = dataclasses.replace(Config().grid, size_xy_m=1.0, height_span_m=0.5,
                               height_below_m=0.3, z_scroll_step_m=0.1, occ_min=occ_min)
    gmap = GlobalMap(grid.resolution_xy_m, grid.global_tile_cells)
    bmap = BaseMap(grid, center_m=(0.0, 0.0, 0.0), global_map=gmap)
    nx, ny, nz = bmap.shape
    with bmap.edit() as c:
        levels = rng.integers(0, nz, size=3)
        for sx in range(nx):
            for sy in range(ny):
                r = rng.random()
                if r < 0.15:
                    continue  # never measured
                gz = int(levels[int(rng.integers(0, 3))]) + int(rng.integers(-2, 3))
                gz = min(max(gz, 0), nz - 1)
                c["occ"][sx, sy, gz] = rng.choice([0.3, 0.6, 0.9])
                c["cred"][sx, sy, gz] = rng.choice([0.25, 0.5, 0.75, float(rng.random())])
                if rng.random() < 0.2:  # a second surface above
                    c["occ"][sx, sy, min(gz + int(rng.integers(1, 20)), nz - 1)] = 0.8
    return bmap, gmap


def _same(a: Decision, b: Decision) -> None:
    for name in ("index", "t_ns", "leg", "scan_request", "n_defined", "n_cells",
                 "chosen_cell"):
        assert getattr(a, name) == getattr(b, name), name
    assert np.float64(a.cred_l).tobytes() == np.float64(b.cred_l).tobytes()
    for name in ("nominal_m", "chosen_m", "step_xy_m", "workspace_xy_m"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    fa, fb = a.foot_map, b.foot_map
    for name in ("elevation_m", "credibility", "origin_xy_m"):
        x, y = getattr(fa, name), getattr(fb, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert fa.cell_m == fb.cell_m and fa.z_range_m == fb.z_range_m


@pytest.mark.parametrize("seed", range(8))
def test_decide_at_equals_foot_map_and_decide(seed: int) -> None:
    rng = np.random.default_rng(seed)
    bmap, gmap = _random_map(rng, occ_min=(0.6, 0.6, 0.3, 0.5)[seed % 4])
    z0 = bmap.origin_index[2] * bmap.resolution_m[2]
    for trial in range(60):
        map_size, cell = [(0.35, 0.05), (0.35, 0.05), (0.2, 0.03), (0.4, 0.08)][trial % 4]
        # mostly inside the window; some near or over its border (the global-map path)
        p_v = np.array([rng.uniform(-0.45, 0.45), rng.uniform(-0.45, 0.45),
                        z0 + rng.uniform(0.0, 0.5)])
        if trial % 5 == 0:
            p_v[:2] = np.round(p_v[:2] / 0.05) * 0.05  # on cell borders: ties of distance
        ws = [None, p_v[:2] + rng.normal(0, 0.05, 2), np.array([np.nan, 0.0]),
              p_v[:2] + 0.5][trial % 4]
        kw = dict(map_size_m=map_size, cell_m=cell, reach_up_m=float(rng.choice([0.0, 0.15])),
                  reach_down_m=float(rng.choice([0.05, 0.2])))
        k_l = ("paper", "edge")[trial % 2]
        dec = dict(cred_min=0.4, k_l=k_l, index=trial, t_ns=1000 * trial, leg="LF",
                   step_xy_m=rng.normal(0, 0.05, 2),
                   workspace_xy_m=ws, workspace_m=float(rng.choice([0.0, 0.1, 0.3])))
        ref = decide(foot_map(bmap, gmap, p_v[:2], float(p_v[2]), **kw), p_v, **dec)
        got = decide_at(bmap, gmap, p_v, **kw, **dec)
        _same(got, ref)


def test_decide_at_without_a_map_is_undefined_like_decide() -> None:
    p_v = np.array([0.1, 0.2, 0.0])
    kw = dict(map_size_m=0.35, cell_m=0.05, reach_up_m=0.15, reach_down_m=0.2)
    dec = dict(cred_min=0.4, k_l="edge", index=0, t_ns=0, leg="RM", step_xy_m=np.zeros(2),
               workspace_xy_m=None, workspace_m=0.1)
    got = decide_at(None, None, p_v, **kw, **dec)
    _same(got, decide(foot_map(None, None, p_v[:2], 0.0, **kw), p_v, **dec))
    assert got.chosen_cell is None


def test_decide_at_equals_foot_map_and_decide_at_every_liftoff_of_a_walk() -> None:
    """On a simulated walk's maps, as they stand at each lift-off (window moves, real soles)."""
    from aigtool.footholds import DecisionRecorder
    from aigtool.ingest.serial import decode_bytes
    from aigtool.pipeline import Pipeline
    from aigtool.rules import load_rules
    from aigtool.sim.simulate import settings_from_config, simulate

    cfg = Config()
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=12.0), cfg)
    records, _ = decode_bytes(sim.serial_bytes)
    recorder = DecisionRecorder(cfg.footholds)
    compared: list[int] = []
    c = cfg.footholds

    def both(pipe: Pipeline, event: object) -> None:
        recorder(pipe, event)
        got = recorder.decisions[-1]
        kw = dict(map_size_m=c.map_size_m, cell_m=c.cell_m, reach_up_m=c.reach_up_m,
                  reach_down_m=c.reach_down_m)
        ref = decide(foot_map(pipe.base_map, pipe.global_map, got.nominal_m[:2],
                              float(got.nominal_m[2]), **kw), got.nominal_m,
                     cred_min=c.cred_min, k_l=c.k_l, index=got.index, t_ns=got.t_ns,
                     leg=got.leg, step_xy_m=got.step_xy_m,
                     workspace_xy_m=got.workspace_xy_m, workspace_m=c.workspace_m)
        _same(got, ref)
        compared.append(got.n_defined)

    pipe = Pipeline(cfg, load_rules(None), pose_source="legs", on_liftoff=both)
    for start in range(0, len(records), 9):
        pipe.feed(records[start:start + 9])
    assert len(compared) >= 20 and max(compared) > 0  # decisions on a mapped ground
