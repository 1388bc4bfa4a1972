"""The picture of one foothold decision (`footholds --plot`)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from aigtool.report.footplot import write_decision_png
from aigtool.report.png import NOT_CREDIBLE_COLOR


def test_the_three_cell_states_and_determinism(tmp_path: Path) -> None:
    elev = np.zeros((7, 7))
    elev[0, :] = np.nan  # never seen
    cred = np.full((7, 7), 0.8)
    cred[:, :3] = 0.1  # seen, not credible
    kw = dict(origin_xy_m=(1.0, -0.2), cell_m=0.05, nominal_xy_m=(1.17, -0.02),
              chosen_xy_m=(1.175, 0.025), title="decision 3", cred_min=0.25, frame="map",
              subtitle="run.mcap, 12 s")
    a = write_decision_png(tmp_path / "a.png", elev, cred, **kw)  # type: ignore[arg-type]
    b = write_decision_png(tmp_path / "b.png", elev.copy(), cred, **kw)  # type: ignore[arg-type]
    assert a.read_bytes() == b.read_bytes()
    pixels = matplotlib.image.imread(a)[:, :, :3]
    grey = np.array([int(NOT_CREDIBLE_COLOR[k:k + 2], 16) / 255 for k in (1, 3, 5)])
    assert np.isclose(pixels, grey, atol=0.01).all(axis=2).sum() > 500  # the grey cells
    with pytest.raises(ValueError, match="cred_min must be in"):
        write_decision_png(tmp_path / "c.png", elev, cred, **(kw | {"cred_min": 2.0}))  # type: ignore[arg-type]
