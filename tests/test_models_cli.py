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


def test_compare_decodes_once_and_reports_every_model(short_walk: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    import aigtool.ingest.detect as detect

    calls = []
    real = detect.open_log

    def counting(*args: Any, **kwargs: Any) -> Any:
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(detect, "open_log", counting)
    out = tmp_path / "cmp"
    code, stdout, err = cli("compare", short_walk / "parcours.mcap", "--survey",
                            short_walk / "survey.ply", "--truth", short_walk / "truth.csv",
                            "--models", "aig,logodds,kalman", "--passes", "2", "-o", out,
                            "--json")
    assert code == 0, err
    assert len(calls) == 1  # one decoding for three models
    report = json.loads(stdout)
    assert set(report["models"]) == {"aig", "logodds", "kalman"}
    for m in report["models"].values():
        for key in ("elevation_mae_m", "elevation_p95_m", "coverage", "false_obstacle_rate",
                    "outlier_acceptance", "scans_to_target", "update_s"):
            assert key in m
        assert [p["k"] for p in m["curve"]] == [1, 2]
    for name in ("compare.csv", "compare.json", "compare.png", "curve.csv", "curve.png",
                 "aig/map.aig", "logodds/map.aig", "kalman/map.aig"):
        assert (out / name).is_file(), name
    _, meta = load_map(out / "logodds" / "map.aig")
    assert meta["model"]["name"] == "logodds"
    # the same models give the same numbers (timings aside)
    code2, stdout2, _ = cli("compare", short_walk / "parcours.mcap", "--survey",
                            short_walk / "survey.ply", "--truth", short_walk / "truth.csv",
                            "--models", "aig,logodds,kalman", "--passes", "2", "-o", out,
                            "--json", "--force")
    again = json.loads(stdout2)
    for name in report["models"]:
        for d in (report, again):
            d["models"][name].pop("update_s")
            d["models"][name].pop("pipeline_s")
    assert again["models"] == report["models"]


@pytest.mark.parametrize(("models", "message"), [
    ("aig,octomap", "unknown model 'octomap'"), ("", "--models needs"), (" , ", "--models needs")])
def test_compare_bad_models_one_line(short_walk: Path, tmp_path: Path, models: str,
                                     message: str) -> None:
    code, out, err = cli("compare", short_walk / "parcours.mcap", "--survey",
                         short_walk / "survey.ply", "--models", models, "-o", tmp_path / "c")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "c").exists()


def test_compare_survey_not_overlapping_one_line(short_walk: Path, tmp_path: Path) -> None:
    far = tmp_path / "far.csv"
    far.write_text("x,y,z\n" + "".join(f"{100 + i * 0.02},{100 + j * 0.02},0.0\n"
                                       for i in range(20) for j in range(20)))
    code, out, err = cli("compare", short_walk / "parcours.mcap", "--survey", far, "--truth",
                         short_walk / "truth.csv", "--models", "logodds", "--passes", "1",
                         "-o", tmp_path / "c")
    assert code == 1 and out == ""
    # one error line; the lines before it are the progress display's stages (stderr is no
    # terminal here), which -q silences
    lines = err.strip().splitlines()
    assert [x for x in lines if not x.startswith("compare: ")] == lines[-1:]
    assert lines[-1].startswith("Error: ") and "does not overlap" in lines[-1]
    assert not (tmp_path / "c").exists()
    code, _, err = cli("compare", short_walk / "parcours.mcap", "--survey", far, "--truth",
                       short_walk / "truth.csv", "--models", "logodds", "--passes", "1",
                       "-o", tmp_path / "c", "-q")
    assert code == 1 and len(err.strip().splitlines()) == 1 and "does not overlap" in err


@pytest.mark.parametrize("name", ["aig", "vfh"])
def test_replay_of_the_recorded_batches_is_the_pipelines_map(short_walk: Path,
                                                             name: str) -> None:
    import numpy as np

    from aigtool.build import read_log, run_pipeline
    from aigtool.compare import _make_model, _Recording, replay
    from aigtool.rules import gain_table, load_rules

    cfg = Config()
    rules = load_rules(None)
    s = cfg.sensors
    gains = gain_table(rules, [s.laser.quality, s.ir.quality, s.foot.quality, s.scanner.quality])
    log = read_log(short_walk / "parcours.mcap", cfg)
    rec = _Recording(_make_model(name, gains), record=True)
    pipe = run_pipeline(log.ordered, cfg, rules, cell_model=rec)
    gmap, bmap = replay(rec.ops, cfg.grid, _make_model(name, gains))
    assert bmap is not None and pipe.base_map is not None
    assert bmap.origin_index == pipe.base_map.origin_index
    assert bmap.cells.tobytes() == pipe.base_map.cells.tobytes()
    la, _ = gmap.to_layers()
    lb, _ = pipe.global_map.to_layers()
    assert la.keys() == lb.keys() and all(np.array_equal(la[k], lb[k], equal_nan=True)
                                          for k in la)
    # a cap of k readings per column changes the map, and k large enough does not
    _, capped = replay(rec.ops, cfg.grid, _make_model(name, gains), cap=1)
    assert capped is not None and capped.cells.tobytes() != bmap.cells.tobytes()
    _, big = replay(rec.ops, cfg.grid, _make_model(name, gains), cap=10**6)
    assert big is not None and big.cells.tobytes() == bmap.cells.tobytes()


def test_footholds_replay_uses_the_builds_model(short_walk: Path, tmp_path: Path) -> None:
    from aigtool.commands.footholds import _build_model

    assert cli("build", short_walk / "parcours.mcap", "-o", tmp_path / "v", "-q",
               "--model", "vfh")[0] == 0
    from aigtool.report.builddir import BuildDir

    model = _build_model(BuildDir(tmp_path / "v"))
    assert model is not None and model.name == "vfh"
    assert _build_model(BuildDir(tmp_path)) is None  # no map.aig: the AIG
