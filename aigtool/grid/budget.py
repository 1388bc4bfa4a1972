"""The memory a base-map window needs, and the check that refuses a window the machine cannot hold.

The base map keeps its cells in blocks allocated on first touch
(:class:`~aigtool.grid.blocks.BlockStore`, docs/storage.md): a window costs its block table (4
bytes per block of the window) from the start, and each block its sensors touch costs
:func:`block_bytes` (the 15-byte records and the 1-byte marks of its cells, and a 32-byte link
row), so the memory of a build grows with what is observed, not with the window. What a window
needs at the least (:func:`window_bytes`) is its table and one block per column of blocks: the
ground under the window, seen once. A config whose window needs more than the machine's memory
is refused before any work (:func:`check_window_memory`, called by the build and the pipeline)
with one line that names the config key and the figure (docs/storage.md, "Window size and
resolution").
"""

from __future__ import annotations

import math
import os

from aigtool.config import GridConfig
from aigtool.errors import ConfigError
from aigtool.grid.blocks import LINK_COLUMNS, block_shape
from aigtool.grid.cells import CELL_DTYPE

__all__ = ["BYTES_PER_CELL", "TABLE_BYTES_PER_BLOCK", "block_bytes", "check_window_memory",
           "dense_bytes", "format_bytes", "machine_memory_bytes", "window_blocks",
           "window_bytes", "window_cells"]

BYTES_PER_CELL = CELL_DTYPE.itemsize + 1
"""Bytes of one cell of an allocated block: the record and the cell model's mark byte."""

TABLE_BYTES_PER_BLOCK = 4
"""Bytes of the block table per block of the window (an int32 pool index)."""


def window_cells(grid: GridConfig) -> tuple[int, int, int]:
    """Return the window shape (nx, ny, nz) in cells of `grid` (rounded; no whole-cell check)."""
    nxy = max(1, round(grid.size_xy_m / grid.resolution_xy_m))
    nz = max(1, round(grid.height_span_m / grid.resolution_z_m))
    return nxy, nxy, nz


def window_blocks(grid: GridConfig) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """Return the block sides and the blocks per axis of the window of `grid`."""
    shape = window_cells(grid)
    block = block_shape(shape)
    return block, (shape[0] // block[0], shape[1] // block[1], shape[2] // block[2])


def block_bytes(grid: GridConfig) -> int:
    """Return the bytes of one allocated block of `grid`'s window: cells, marks, link row."""
    return math.prod(window_blocks(grid)[0]) * BYTES_PER_CELL + LINK_COLUMNS * 4


def window_bytes(grid: GridConfig) -> int:
    """Return the least memory the window of `grid` needs: its block table, the shared fresh
    block and one block per column of blocks (the ground under the window)."""
    _, (bx, by, bz) = window_blocks(grid)
    return bx * by * bz * TABLE_BYTES_PER_BLOCK + (1 + bx * by) * block_bytes(grid)


def dense_bytes(grid: GridConfig) -> int:
    """Return the bytes of every cell of the window allocated (the most its blocks can take)."""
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
    """Return the window's least bytes (:func:`window_bytes`); raise ConfigError beyond the memory.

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
        (sx, sy, sz), (bx, by, bz) = window_blocks(grid)
        raise ConfigError(
            f"{where}: key 'grid.size_xy_m' = {grid.size_xy_m:g} m needs a base-map window of "
            f"{nx} x {ny} x {nz} cells (grid.resolution_xy_m = {grid.resolution_xy_m:g} m, "
            f"grid.height_span_m = {grid.height_span_m:g} m at grid.resolution_z_m = "
            f"{grid.resolution_z_m:g} m) whose blocks of {sx} x {sy} x {sz} cells need at least "
            f"{format_bytes(need)} (a table of {bx * by * bz} blocks and one block of "
            f"{block_bytes(grid)} B per column of blocks), more than this machine's "
            f"{format_bytes(have)} of memory")
    return need
