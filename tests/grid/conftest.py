"""Shared fixtures of the grid-core tests: gain tables, small grids and a reference update."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from aigtool.config import Config, GridConfig
from aigtool.grid import fuzzy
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


def _reference_update(state: dict[str, np.ndarray], origin: tuple[int, int, int],
                     obs: dict[tuple[int, int, int], int], kind: int, t_ns: int, motion: float,
                     gains: fuzzy.GainTable) -> dict[str, np.ndarray]:
    """Return the cell arrays after one batch, computed cell by cell in plain Python.

    `state` holds window-order arrays (``BaseMap.window_array``) with the window starting at cell
    `origin`; `obs` maps each observed cell index to 0 (free) or 1 (hit). Eq. 1-3 exactly as the
    paper states them, every read from the pre-batch state.
    """
    occ = state["occ"].astype(np.float64)
    cred = state["cred"].astype(np.float64)
    shape = occ.shape
    out = {k: v.copy() for k, v in state.items()}
    for cell, o in sorted(obs.items()):
        i = tuple(c - oc for c, oc in zip(cell, origin, strict=True))
        terms = []
        for axis in range(3):
            for step in (-1, 1):
                nb = list(i)
                nb[axis] += step
                if 0 <= nb[axis] < shape[axis]:
                    terms.append(abs(o - occ[tuple(nb)] * cred[tuple(nb)]))
        neigh = sum(terms) / len(terms) if terms else 0.0
        count = int(state["count"][i])
        age_ms = 1e12 if count == 0 else max(0, t_ns - int(state["t_last_ns"][i])) / 1e6
        n_sensors = bin(int(state["sensor_mask"][i])).count("1")
        k_cred, k_in = fuzzy.k_gains(gains.kernel_args, kind, motion, neigh, count, age_ms,
                                     n_sensors)
        k_cred, k_in = min(max(k_cred, 0.0), 1.0), min(max(k_in, 0.0), 1.0)
        out["occ"][i] = (1 - k_in) * occ[i] + k_in * o
        out["cred"][i] = (1 - k_in) * cred[i] + k_in * k_cred
        out["count"][i] = min(count + 1, 65535)
        out["t_last_ns"][i] = t_ns
        out["sensor_mask"][i] |= 1 << kind
    return out


@pytest.fixture(scope="session")
def small_grid() -> Any:
    """Factory of small GridConfigs (keyword overrides allowed)."""
    return _small_grid


@pytest.fixture(scope="session")
def reference_update() -> Any:
    """The plain-Python reference of one batch update (see :func:`_reference_update`)."""
    return _reference_update
