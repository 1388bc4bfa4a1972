"""The survey as survey stations measure it: rays, occlusion holes and the survey's own noise."""

from __future__ import annotations

import numpy as np

from aigtool.sim.simulate import SURVEY_STATIONS, station_survey, survey_points
from aigtool.sim.terrain import Box, Plane, Terrain

# a floor 4 m long with a wall of 60 cm along it, 30-40 cm beside the stations' line (y = 0)
WALL = Box(0.5, 3.5, 0.30, 0.40, 0.60)
COURSE = Terrain("test", (Plane(0.0), WALL), np.array([[0.0, 0.0], [4.0, 0.0]]),
                 (0.0, 4.0, -1.0, 1.0))


def test_stations_see_the_surface_with_their_own_noise() -> None:
    pts = station_survey(COURSE, 0.02, 0.002, np.random.default_rng(0))
    grid = survey_points(COURSE, 0.02, 0.0, np.random.default_rng(0))
    assert 0.8 * len(grid) < len(pts) <= len(grid) + SURVEY_STATIONS
    truth = COURSE.height(pts[:, 0], pts[:, 1])
    err = pts[:, 2] - truth
    floor = (truth == 0.0) & (pts[:, 2] < 0.1)  # not on the wall's faces
    # the noise is along the rays (steep near a station, grazing far off): a few mm in z
    assert 0.0 < np.median(np.abs(err[floor])) < 0.002 and np.std(err[floor]) < 0.005
    # the points do not lie on the aiming grid: they are where the rays met the terrain
    on_grid = np.isclose(np.round(pts[:, 0] / 0.02) * 0.02, pts[:, 0], atol=1e-4)
    assert on_grid.mean() < 0.5


def test_what_no_station_sees_is_a_hole() -> None:
    pts = station_survey(COURSE, 0.02, 0.002, np.random.default_rng(0))
    # just behind the wall (seen from 1.6 m, the floor is hidden up to y = 0.64): no points
    shadow = (pts[:, 0] > 1.0) & (pts[:, 0] < 3.0) & (pts[:, 1] > 0.42) & (pts[:, 1] < 0.58)
    beside = (pts[:, 0] > 1.0) & (pts[:, 0] < 3.0) & (pts[:, 1] > -0.58) & (pts[:, 1] < -0.42)
    assert beside.sum() > 20
    assert shadow.sum() == 0
    # and the wall's top is measured
    top = np.abs(pts[:, 2] - 0.60) < 0.01
    assert top.sum() > 5
