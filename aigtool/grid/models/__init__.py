"""The cell-update models of the grid: the AIG and the baselines it is compared with.

``aig`` is the advanced inference grid (fuzzy gains, docs/fuzzy-rules.md); the baselines,
each behind the same interface and writing the same cell record (docs/models.md):

========== ===============================================================================
``logodds`` OctoMap's log-odds occupancy (:class:`~.logodds.LogOdds`)
``vfh``     the VFH / HIMM certainty grid (:class:`~.vfh.Himm`)
``kalman``  elevation_mapping's per-column height and variance (:class:`~.kalman.ColumnKalman`)
``constant`` the AIG's equations with constant gains (:class:`~.constant.ConstantGains`)
========== ===============================================================================

A model has ``name``, ``params()`` (recorded in map.aig), ``occ_min`` (the occupancy Alg. 1
needs for a surface cell, or None for the grid's ``occ_min``) and ``integrate(blocks, window,
batches) -> (B, 3)`` hits, free cells and clipped rays (`blocks`: the map's
:class:`~aigtool.grid.blocks.BlockStore`).
"""

from __future__ import annotations

from typing import Any

from aigtool.errors import ConfigError

__all__ = ["BASELINES", "MODEL_NAMES", "UnknownModelError", "check_model", "make_baseline",
           "parse_models"]

MODEL_NAMES = ("aig", "logodds", "vfh", "kalman", "constant")
"""Every model name, the default first."""
BASELINES = MODEL_NAMES[1:]


class UnknownModelError(ConfigError):
    """A model name that is not one of :data:`MODEL_NAMES` (a usage error: exit code 2)."""

    exit_code = 2


def check_model(name: str) -> str:
    """Return `name` if it names a model, else raise :class:`UnknownModelError`."""
    if name not in MODEL_NAMES:
        raise UnknownModelError(f"unknown model '{name}' (expected one of "
                                f"{', '.join(MODEL_NAMES)})")
    return name


def make_baseline(name: str) -> Any:
    """Return a fresh baseline model (its published defaults) by name; not for ``aig``."""
    check_model(name)
    if name == "logodds":
        from aigtool.grid.models.logodds import LogOdds
        return LogOdds()
    if name == "vfh":
        from aigtool.grid.models.vfh import Himm
        return Himm()
    if name == "kalman":
        from aigtool.grid.models.kalman import ColumnKalman
        return ColumnKalman()
    if name == "constant":
        from aigtool.grid.models.constant import ConstantGains
        return ConstantGains()
    raise ValueError("the AIG is built from its gain table, not by make_baseline")


def parse_models(text: str) -> tuple[str, ...]:
    """Return the model names of a comma-separated list (each once, in the given order).

    Raises
    ------
    UnknownModelError
        An empty list or an unknown name.
    """
    names = [t.strip() for t in text.split(",")]
    if not text.strip() or not all(names):
        raise UnknownModelError(f"--models needs a comma-separated list of models (from "
                                f"{', '.join(MODEL_NAMES)}), got '{text}'")
    out: list[str] = []
    for n in names:
        if check_model(n) not in out:
            out.append(n)
    return tuple(out)
