"""The window's memory figure, and the refusal of a window the machine cannot hold."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from aigtool.cli import main
from aigtool.config import Config
from aigtool.errors import ConfigError
from aigtool.grid.basemap import BaseMap
from aigtool.grid.budget import (
    BYTES_PER_CELL,
    block_bytes,
    check_window_memory,
    dense_bytes,
    format_bytes,
    machine_memory_bytes,
    window_blocks,
    window_bytes,
    window_cells,
)
from aigtool.rules import load_rules

REPO = Path(__file__).resolve().parents[2]


def test_window_bytes_count_the_block_table_and_the_ground_blocks() -> None:
    grid = Config().grid
    bmap = BaseMap(grid)
    assert window_cells(grid) == bmap.shape
    assert BYTES_PER_CELL == 16  # the 15-byte record and the mark byte
    assert window_blocks(grid) == (bmap.blocks.block, bmap.blocks.nblocks) == ((16, 16, 8),
                                                                               (10, 10, 25))
    assert block_bytes(grid) == bmap.blocks.block_nbytes() == 2048 * 16 + 32
    # the table, the fresh block 0 and one block per column of blocks
    assert window_bytes(grid) == 10 * 10 * 25 * 4 + (1 + 10 * 10) * (2048 * 16 + 32)
    # nothing observed yet: the table, the fresh block and the counters with the time "never"
    assert bmap.cell_nbytes() == 10 * 10 * 25 * 4 + (2048 * 16 + 32) + 9 * 8
    assert dense_bytes(grid) == bmap.n_cells * 16


def test_a_window_larger_than_the_memory_is_refused_with_the_key_and_figure() -> None:
    grid = dataclasses.replace(Config().grid, size_xy_m=20.0)  # 400 x 400 x 200 cells
    need = 25 * 25 * 25 * 4 + (1 + 25 * 25) * 32800  # 19.6 MiB, not the 610 MiB of all cells
    assert check_window_memory(grid, available_bytes=512 * 2**20) == need
    with pytest.raises(ConfigError) as exc:
        check_window_memory(grid, "my.toml", available_bytes=16 * 2**20)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("my.toml: key 'grid.size_xy_m' = 20 m")
    assert "400 x 400 x 200 cells" in msg and "19.6 MiB" in msg and "16.0 MiB" in msg
    assert "blocks of 16 x 16 x 8 cells" in msg and "15625 blocks" in msg


def test_build_refuses_a_window_beyond_the_machine_before_reading(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    have = machine_memory_bytes()
    assert have is not None
    # 20,000 x 20,000 x 20,000 cells, the largest window the config's limits allow: a block
    # table of 3.9 billion blocks and 1.56 million ground blocks of 40 KiB, 74 GiB.
    huge = dataclasses.replace(Config().grid, size_xy_m=100.0, resolution_xy_m=0.005,
                               height_span_m=20.0, height_below_m=1.2, resolution_z_m=0.001)
    if window_bytes(huge) <= have:
        pytest.skip("this machine holds even the largest window's least memory")
    cfg = tmp_path / "huge.toml"
    cfg.write_text("[grid]\nsize_xy_m = 100.0\nresolution_xy_m = 0.005\n"
                   "height_span_m = 20.0\nheight_below_m = 1.2\nresolution_z_m = 0.001\n")
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["build", str(REPO / "sample_logs/parcours/parcours.mcap"), "-o", str(out),
              "--config", str(cfg), "--quiet"])
    assert exc.value.code != 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "grid.size_xy_m" in lines[0] and "20000 x 20000 x 20000 cells" in lines[0]
    assert format_bytes(window_bytes(huge)) == "62.3 GiB" and "62.3 GiB" in lines[0]
    assert not out.exists()


def test_pipeline_refuses_the_window_too() -> None:
    from aigtool.pipeline import Pipeline

    cfg = Config()
    cfg.grid = dataclasses.replace(cfg.grid, size_xy_m=100.0, resolution_xy_m=0.005,
                                   height_span_m=20.0, resolution_z_m=0.001)
    have = machine_memory_bytes()
    if have is not None and window_bytes(cfg.grid) <= have:
        pytest.skip("this machine holds even the largest window's least memory")
    with pytest.raises(ConfigError, match="grid.size_xy_m"):
        Pipeline(cfg, load_rules(None))


def test_a_20_m_window_at_5_x_5_x_1_cm_is_not_sized_by_its_volume() -> None:
    from aigtool.pipeline import Pipeline

    cfg = Config()
    cfg.grid = dataclasses.replace(cfg.grid, size_xy_m=20.0)  # 32 million cells, 610 MiB dense
    Pipeline(cfg, load_rules(None))  # not refused, whatever the machine
    assert check_window_memory(cfg.grid, available_bytes=64 * 2**20) < 25 * 2**20
    bmap = BaseMap(cfg.grid)  # the table and the fresh block: 0.1 MiB before any ray
    assert bmap.cell_nbytes() == 25 * 25 * 25 * 4 + 32800 + 9 * 8
