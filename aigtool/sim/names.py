"""The simulator's terrain and log-format names, without importing the simulator.

`aigtool simulate --help` lists them; the CLI's help must not import numpy (docs/performance.md,
"Whole-process targets"), and the terrains and writers do.
"""

from __future__ import annotations

__all__ = ["FORMATS", "TERRAIN_NAMES"]

TERRAIN_NAMES: tuple[str, ...] = ("parcours", "outdoor", "flat", "slope", "stairs", "blocks")
"""The terrains of :func:`aigtool.sim.terrain.make_terrain`, in the order `--help` lists them."""

FORMATS: tuple[str, ...] = ("mcap", "ros2", "ros1", "serial")
"""Log formats `aigtool simulate --format` writes."""
