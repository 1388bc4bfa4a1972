"""Shared fixture of the footholds tests: one short simulated parcours, built once."""

from __future__ import annotations

from pathlib import Path

import pytest

from aigtool.build import run_build
from aigtool.config import Config
from aigtool.rules import load_rules
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate


@pytest.fixture(scope="session")
def parcours_build(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 45-second parcours walk (up the first 8 cm step) built once: (build dir, truth.csv)."""
    cfg = Config()
    root = tmp_path_factory.mktemp("fh")
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=45.0), cfg)
    write_outputs(sim, root / "sim", ("mcap",), cfg=cfg)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)  # aigtool-out/latest goes into the temporary directory
        run_build((root / "sim" / "parcours.mcap").resolve(), root / "build", cfg,
                  load_rules(None), force=False)
    return root / "build", root / "sim" / "truth.csv"
