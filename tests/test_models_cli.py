"""`aigtool build --model`, `aigtool diff --any-model` and `aigtool compare` as a user runs them."""

from __future__ import annotations

import contextlib
import copy
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from aigtool.cli import main
from aigtool.config import Config
from aigtool.report.files import load_map, save_map
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate


@pytest.fixture(scope="module")
def short_walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-second parcours walk (log, survey, truth)."""
    cfg = Config()
    out = tmp_path_factory.mktemp("sim") / "parcours"
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=12.0), cfg)
    write_outputs(sim, out, ("mcap",), cfg=cfg)
    return out


def cli(*args: str | Path) -> tuple[int, str, str]:
    err, outs = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(outs):
        try:
            main([str(a) for a in args])
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, outs.getvalue(), err.getvalue()


def test_build_model_records_the_model_and_its_threshold(short_walk: Path,
                                                          tmp_path: Path) -> None:
    log = short_walk / "parcours.mcap"
    assert cli("build", log, "-o", tmp_path / "aig", "-q")[0] == 0
    assert cli("build", log, "-o", tmp_path / "lo", "-q", "--model", "logodds")[0] == 0
    _, meta_aig = load_map(tmp_path / "aig" / "map.aig")
    _, meta_lo = load_map(tmp_path / "lo" / "map.aig")
    assert "model" not in meta_aig  # the AIG's map is what it always was
    assert meta_lo["model"] == {"name": "logodds", "params": {
        "prob_hit": 0.7, "prob_miss": 0.4, "clamp_min": 0.1192, "clamp_max": 0.971,
        "occupancy_threshold": 0.5}}
    assert 0.5 < meta_lo["base"]["grid"]["occ_min"] < 0.5 + 1e-12
    # two models' maps are refused by diff unless --any-model
    code, out, err = cli("diff", tmp_path / "aig", tmp_path / "lo")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "--any-model" in err
    assert cli("diff", tmp_path / "aig", tmp_path / "lo", "--any-model")[0] == 1


def test_unknown_model_is_one_line_exit_2(short_walk: Path, tmp_path: Path) -> None:
    code, out, err = cli("build", short_walk / "parcours.mcap", "-o", tmp_path / "x", "-q",
                         "--model", "octomap")
    assert code == 2 and out == ""
    assert err.strip().splitlines() == ["Error: unknown model 'octomap' (expected one of aig, "
                                        "logodds, vfh, kalman, constant)"]
    assert not (tmp_path / "x").exists()


def test_diff_of_same_model_maps_is_allowed(tmp_path: Path,
                                            small_map: Callable[..., Any]) -> None:
    layers, meta = small_map()
    a = copy.deepcopy(meta)
    a["model"] = {"name": "vfh", "params": {}}
    pa = save_map(tmp_path / "a.aig", layers, a, force=False)
    pb = save_map(tmp_path / "b.aig", layers, copy.deepcopy(a), force=False)
    pc = save_map(tmp_path / "c.aig", layers, meta, force=False)
    assert cli("diff", pa, pb)[0] == 0
    assert cli("diff", pa, pc)[0] == 2
    assert cli("diff", pa, pc, "--any-model")[0] == 0
