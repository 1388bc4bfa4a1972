"""The memory a base-map window needs, and the check that refuses a window the machine cannot hold.

The base map is a dense ring buffer (docs/grid.md): every cell of the window costs its 19-byte
record (:data:`~aigtool.grid.cells.CELL_DTYPE`) and the cell model's 1-byte mark, whether it is
ever observed or not, so the window's size and resolution decide the memory of a build. A config
whose window needs more memory than the machine has is refused before any work
(:func:`check_window_memory`, called by the build and the pipeline) with one line that names the
config key and the figure (docs/grid.md, "Memory of the window").
"""

from __future__ import annotations

import math
import os

from aigtool.config import GridConfig
from aigtool.errors import ConfigError
from aigtool.grid.cells import CELL_DTYPE

__all__ = ["BYTES_PER_CELL", "check_window_memory", "format_bytes", "machine_memory_bytes",
           "window_bytes", "window_cells"]

BYTES_PER_CELL = CELL_DTYPE.itemsize + 1
"""Bytes of one window cell: the record and the cell model's mark byte."""


def window_cells(grid: GridConfig) -> tuple[int, int, int]:
    """Return the window shape (nx, ny, nz) in cells of `grid` (rounded; no whole-cell check)."""
    nxy = max(1, round(grid.size_xy_m / grid.resolution_xy_m))
    nz = max(1, round(grid.height_span_m / grid.resolution_z_m))
    return nxy, nxy, nz


def window_bytes(grid: GridConfig) -> int:
    """Return the bytes the window of `grid` occupies: every cell's record and mark byte."""
    return math.prod(window_cells(grid)) * BYTES_PER_CELL


def machine_memory_bytes() -> int | None:
    """Return the machine's physical memory in bytes, or None where the system does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def format_bytes(n: float) -> str:
    """Return `n` bytes as a short figure with a binary unit, e.g. ``'1.5 GiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024.0 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    raise AssertionError("unreachable")  # pragma: no cover


def check_window_memory(grid: GridConfig, where: str = "config",
                        available_bytes: int | None = None) -> int:
    """Return the window's bytes; raise ConfigError when they exceed the machine's memory.

    Parameters
    ----------
    grid : GridConfig
        The ``[grid]`` section.
    where : str
        Where the config came from (a file name), the start of the message.
    available_bytes : int, optional
        The memory to check against; by default the machine's physical memory
        (:func:`machine_memory_bytes`; no check when it is unknown).

    Raises
    ------
    ConfigError
        One line naming ``grid.size_xy_m`` and the figures.
    """
    need = window_bytes(grid)
    have = machine_memory_bytes() if available_bytes is None else int(available_bytes)
    if have is not None and need > have:
        nx, ny, nz = window_cells(grid)
        raise ConfigError(
            f"{where}: key 'grid.size_xy_m' = {grid.size_xy_m:g} m needs a base-map window of "
            f"{nx} x {ny} x {nz} cells (grid.resolution_xy_m = {grid.resolution_xy_m:g} m, "
            f"grid.height_span_m = {grid.height_span_m:g} m at grid.resolution_z_m = "
            f"{grid.resolution_z_m:g} m) = {format_bytes(need)} at {BYTES_PER_CELL} B per cell, "
            f"more than this machine's {format_bytes(have)} of memory")
    return need
