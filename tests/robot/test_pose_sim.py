"""Leg odometry with the IMU calibrated at rest, end to end on a simulated walk."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aigtool.build import run_pipeline
from aigtool.config import Config
from aigtool.ingest.order import sorted_records
from aigtool.rules import load_rules
from aigtool.sim.simulate import settings_from_config, simulate


@pytest.fixture(scope="module")
def flat_walk() -> tuple[Config, list, np.ndarray]:
    """A 30 s walk on flat ground (1.6 m) with the simulator's IMU biases and slip."""
    cfg = Config()
    sim = simulate(settings_from_config(cfg, "flat", duration_s=30.0), cfg)
    ordered, _ = sorted_records(sim.log_records)
    return cfg, ordered, sim.truth.body_xyz_m


def height_error_m(cfg: Config, ordered: list, truth_xyz: np.ndarray) -> np.ndarray:
    pipe = run_pipeline(ordered, cfg, load_rules(None))
    _, est = pipe.trajectory
    assert len(est) == len(truth_xyz)
    # the body height above the start ground: the truth's ground is z = 0 on flat terrain
    return est[:, 2] - truth_xyz[:, 2]


def test_calibrated_imu_keeps_the_height(flat_walk: tuple[Config, list, np.ndarray]) -> None:
    cfg, ordered, truth = flat_walk
    err = height_error_m(cfg, ordered, truth)
    assert np.abs(err).max() < 0.008, np.abs(err).max()  # uncalibrated: 2.3 cm


def test_without_the_calibration_the_biases_make_it_drift(
        flat_walk: tuple[Config, list, np.ndarray]) -> None:
    cfg, ordered, truth = flat_walk
    off = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, calibrate_at_rest=False))
    err = height_error_m(off, ordered, truth)
    assert np.abs(err[-1]) > 0.01, err[-1]
