"""Shared fixtures of the grid-core tests: gain tables, the AIG model and small grids."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from aigtool.config import Config, GridConfig
from aigtool.grid import fuzzy
from aigtool.grid.integrate import Integrator
from aigtool.rules import load_rules


@pytest.fixture(scope="session")
def gains() -> fuzzy.GainTable:
    """The gain table of the shipped rules for the default sensor qualities."""
    s = Config().sensors
    return fuzzy.compile_gain_table(load_rules(None), [s.laser.quality, s.ir.quality,
                                                       s.foot.quality, s.scanner.quality])


def _small_grid(**overrides: Any) -> GridConfig:
    """A 1 m x 1 m x 0.5 m window of 5 x 5 x 1 cm cells (20 x 20 x 50): fast to test on."""
    base = dataclasses.replace(Config().grid, size_xy_m=1.0, height_span_m=0.5,
                               height_below_m=0.3, z_scroll_step_m=0.1)
    return dataclasses.replace(base, **overrides)


@pytest.fixture(scope="session")
def small_grid() -> Any:
    """Factory of small GridConfigs (keyword overrides allowed)."""
    return _small_grid


@pytest.fixture(scope="session")
def integrator(gains: fuzzy.GainTable) -> Integrator:
    """The paper's cell-update model with the shipped gains (one for every test: it may)."""
    return Integrator(gains)


@pytest.fixture
def encode_threads(monkeypatch: pytest.MonkeyPatch) -> Any:
    """Return ``spy(threads)``: map.aig's encoder set to `threads` threads (mapfile).

    ``spy`` returns the set that receives the id of every thread that stores a layer.
    """
    import threading

    from aigtool.grid import mapfile

    def spy(threads: int) -> set[int]:
        seen: set[int] = set()
        real = mapfile._stored

        def stored(name: str, value: Any, compress: bool) -> Any:
            seen.add(threading.get_ident())
            return real(name, value, compress)

        monkeypatch.setattr(mapfile, "_stored", stored)
        monkeypatch.setattr(mapfile, "_encode_threads", lambda: threads)
        return seen

    return spy
