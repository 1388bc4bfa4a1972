"""An IMU bias beyond the rest calibration's limit does not drift the map (docs/robot.md).

Four times the simulator's IMU biases put the accelerometer's gravity about 0.03 rad away from
the feet's attitude at rest, beyond ``pose.rest_tilt_max_rad``, so the rest calibration leaves
the accelerometer alone; the walking estimate of its tilt (aigtool/robot/attitude.py) removes
it. Without it the map of a flat floor rises 3 cm in 25 s and most cells read as obstacles.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aigtool.build import run_pipeline
from aigtool.config import Config
from aigtool.ingest.order import sorted_records
from aigtool.pipeline import Pipeline
from aigtool.rules import load_rules
from aigtool.sim.simulate import settings_from_config, simulate

SCALE = 4.0


def biased(cfg: Config, scale: float) -> Config:
    """Return `cfg` with the simulator's IMU bias sigmas times `scale`."""
    return dataclasses.replace(cfg, sim=dataclasses.replace(
        cfg.sim, gyro_bias_rps=cfg.sim.gyro_bias_rps * scale,
        accel_bias_mps2=cfg.sim.accel_bias_mps2 * scale))


def map_heights(pipe: Pipeline) -> np.ndarray:
    """Return the heights of the classified cells of the build's 2D map (a flat floor: z = 0)."""
    assert pipe.base_map is not None
    gmap = pipe.base_map.global_with_window()
    box = gmap.defined_bounds()
    assert box is not None
    gx0, gy0, gx1, gy1 = box
    r = gmap.raster(gx0, gy0, gx1 - gx0, gy1 - gy0)
    keep = np.isfinite(r.elevation_m) & (r.credibility >= pipe.cfg.grid.cred_min)
    return r.elevation_m[keep].astype(np.float64)


@pytest.fixture(scope="module")
def flat_walk_4x() -> tuple[Config, Pipeline, np.ndarray]:
    """A 25 s walk on flat ground (1.3 m) with four times the IMU biases; its pipeline."""
    cfg = biased(Config(), SCALE)
    sim = simulate(settings_from_config(cfg, "flat", duration_s=25.0), cfg)
    ordered, _ = sorted_records(sim.log_records)
    pipe = run_pipeline(ordered, Config(), load_rules(None))
    return cfg, pipe, sim.truth.body_xyz_m


def test_the_rest_calibration_refuses_this_bias(flat_walk_4x: tuple) -> None:
    _, pipe, _ = flat_walk_4x
    att = pipe.pose_state._attitude
    assert att.calibrated == (True, False)
    # the walking estimate took over: about the 27 and -18 mrad the bias gives
    np.testing.assert_allclose(att.walking_tilt_offset_rad, [0.027, -0.018], atol=0.004)


def test_a_bias_beyond_the_rest_limit_does_not_drift_the_map(flat_walk_4x: tuple) -> None:
    _, pipe, truth = flat_walk_4x
    h = map_heights(pipe)
    assert len(h) > 100
    # without the walking estimate: map bias +3.0 cm, 56 % of the cells false obstacles (more
    # than 3 cm above the floor), the body 4 cm too high at the end; with it +0.7 cm and 0.7 %
    assert abs(h.mean()) < 0.015, h.mean()
    assert (h > 0.03).mean() < 0.05, (h > 0.03).mean()
    _, est = pipe.trajectory
    assert np.abs(est[:, 2] - truth[:, 2]).max() < 0.02


def test_the_walking_estimate_does_not_depend_on_the_chunks(flat_walk_4x: tuple) -> None:
    """Fed in pieces of 97 records, the pipeline gives the same poses bit for bit."""
    cfg, pipe, _ = flat_walk_4x
    sim = simulate(settings_from_config(cfg, "flat", duration_s=25.0), cfg)
    ordered, _ = sorted_records(sim.log_records)
    pieces = Pipeline(Config(), load_rules(None))
    for start in range(0, len(ordered), 97):
        pieces.feed(ordered[start:start + 97])
    t1, p1 = pipe.trajectory
    t2, p2 = pieces.trajectory
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(p1, p2)
