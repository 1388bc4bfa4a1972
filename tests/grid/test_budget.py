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
    check_window_memory,
    machine_memory_bytes,
    window_bytes,
    window_cells,
)
from aigtool.rules import load_rules

REPO = Path(__file__).resolve().parents[2]


def test_window_bytes_counts_record_and_mark_of_every_cell() -> None:
    grid = Config().grid
    bmap = BaseMap(grid)
    assert window_cells(grid) == bmap.shape
    assert BYTES_PER_CELL == 20
    assert window_bytes(grid) == bmap.n_cells * 20 == bmap.cell_nbytes() + bmap.n_cells


def test_a_window_larger_than_the_memory_is_refused_with_the_key_and_figure() -> None:
    grid = dataclasses.replace(Config().grid, size_xy_m=20.0)  # 400 x 400 x 200 cells
    assert check_window_memory(grid, available_bytes=10**12) == 400 * 400 * 200 * 20
    with pytest.raises(ConfigError) as exc:
        check_window_memory(grid, "my.toml", available_bytes=512 * 2**20)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("my.toml: key 'grid.size_xy_m' = 20 m")
    assert "400 x 400 x 200 cells" in msg and "610.4 MiB" in msg and "512.0 MiB" in msg


def test_build_refuses_a_window_beyond_the_machine_before_reading(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert machine_memory_bytes() is not None
    # 20,000 x 20,000 x 20,000 cells: 160 TB, more than any machine this runs on.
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
    assert "PiB" in lines[0] or "TiB" in lines[0]
    assert not out.exists()


def test_pipeline_refuses_the_window_too() -> None:
    from aigtool.pipeline import Pipeline

    cfg = Config()
    cfg.grid = dataclasses.replace(cfg.grid, size_xy_m=100.0, resolution_xy_m=0.005,
                                   height_span_m=20.0, resolution_z_m=0.001)
    with pytest.raises(ConfigError, match="grid.size_xy_m"):
        Pipeline(cfg, load_rules(None))
