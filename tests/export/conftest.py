"""Shared fixtures of the export, report and API tests: one short simulated walk, built once."""

from __future__ import annotations

from pathlib import Path

import pytest

from aigtool.build import run_build
from aigtool.config import Config
from aigtool.rules import load_rules
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate


@pytest.fixture(scope="session")
def walk_build(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 12-second parcours walk (MCAP) built once with absolute paths: (build dir, sim dir)."""
    cfg = Config()
    root = tmp_path_factory.mktemp("export")
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=12.0), cfg)
    write_outputs(sim, root / "sim", ("mcap", "ros2"), cfg=cfg)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)  # aigtool-out/latest goes into the temporary directory
        run_build((root / "sim" / "parcours.mcap").resolve(), root / "build", cfg,
                  load_rules(None), force=False)
    return root / "build", root / "sim"
