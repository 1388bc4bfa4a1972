"""Suite-wide options and fixtures: `pytest --update-golden` regenerates tests/golden/."""

from __future__ import annotations

from typing import Any

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    """Add ``--update-golden``: the golden tests write fresh golden files and skip."""
    parser.addoption("--update-golden", action="store_true", default=False,
                     help="Regenerate the golden maps in tests/golden/ from fresh builds of the "
                          "sample logs (the golden tests then write them and skip).")


@pytest.fixture(scope="session")
def update_golden(request: pytest.FixtureRequest) -> bool:
    """Return whether ``--update-golden`` was given."""
    return bool(request.config.getoption("--update-golden"))


@pytest.fixture(scope="session")
def small_map() -> Any:
    """Return a factory of small, fully known maps: ``small_map(**changes) -> (layers, meta)``.

    The map has a base window of 10 x 10 x 20 cells (5 cm x 5 cm x 1 cm) at cell origin
    (0, 0, -5) with a floor at z cell 2 (centre 0.025 m) in every column, occ 0.9, cred 0.6,
    count 3, t_last 5 s, laser bit; and a global map (tiles of 8 cells) holding a 4 x 4 patch at
    cells [-6, -2) x [-6, -2), height 0.1 m, credibility 0.5, t 1 s, outside the window.
    Keyword `origin_index` moves the window (the floor moves with it).
    """
    def make(origin_index: tuple[int, int, int] = (0, 0, -5)) -> tuple[dict[str, Any],
                                                                        dict[str, Any]]:
        import numpy as np

        from aigtool.config import GridConfig
        from aigtool.grid.basemap import BaseMap
        from aigtool.grid.globalmap import GlobalMap

        grid = GridConfig(size_xy_m=0.5, height_span_m=0.2, height_below_m=0.05,
                          global_tile_cells=8)
        gmap = GlobalMap(grid.resolution_xy_m, grid.global_tile_cells)
        # The gain table only serves measurements; these maps are written cell by cell.
        bmap = BaseMap(grid, global_map=gmap)
        bmap.origin_index = origin_index
        floor = 2 % bmap.shape[2]  # the storage slot of z cell 2
        with bmap.edit() as c:
            c["occ"][:, :, floor] = 0.9
            c["cred"][:, :, floor] = 0.6
            c["count"][:, :, floor] = 3
            c["t_last_ns"][:, :, floor] = 5_000_000_000
            c["sensor_mask"][:, :, floor] = 1
        gmap.merge(-6, -6, np.full((4, 4), 0.1), np.full((4, 4), 0.5), 1_000_000_000)
        layers, meta = bmap.to_layers()
        lg, mg = gmap.to_layers()
        layers.update(lg)
        meta.update(mg)
        meta["provenance"] = {"input_sha256": "0" * 64, "config_sha256": "1" * 64,
                              "rules_sha256": "2" * 64, "tool_version": "test"}
        meta["aigtool"] = {"kind": "build", "tool_version": "test"}
        return layers, meta

    return make


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Say in one line why tests were skipped when ../shared/realdata is absent."""
    skipped = terminalreporter.stats.get("skipped", [])
    realdata = [r for r in skipped if "realdata" in str(getattr(r, "longrepr", ""))]
    if realdata:
        terminalreporter.write_line(
            f"{len(realdata)} of the {len(skipped)} skipped tests need the third-party "
            "recordings in ../shared/realdata, which are absent here (see README, Set-up).")
