"""The export registry and the build directory: a toy export written by a real build."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from aigtool.build import run_build
from aigtool.config import Config
from aigtool.errors import BuildDirError, OutputError
from aigtool.report.builddir import BuildDir
from aigtool.report.exports import Export, ExportContext, exports, register, registered
from aigtool.rules import load_rules
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate

DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-second parcours walk as a serial capture."""
    cfg = Config()
    out = tmp_path_factory.mktemp("sim")
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=12.0), cfg)
    write_outputs(sim, out, ("serial",), cfg=cfg)
    return out / "parcours.serial"


def build(log: Path, out: Path) -> dict:
    return run_build(log, out, Config(), load_rules(None), force=False).summary


def write_toy(ctx: ExportContext, path: Path) -> None:
    """The toy export of docs/pipeline.md "Adding an export": a few figures of the build."""
    path.write_text(f"decisions {len(ctx.decisions)}\n"
                    f"cells defined {ctx.summary['map']['cells_defined']}\n"
                    f"input {ctx.provenance['input_sha256']}\n")


def test_a_registered_export_is_written_by_a_build(short_log: Path, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # aigtool-out/latest goes here
    toy = Export("toy.txt", "a few figures of the build", write_toy)
    with registered(toy):
        assert [e.name for e in exports()][-2:] == ["toy.txt", "timing.json"]
        summary = build(short_log, tmp_path / "b")
    assert "toy.txt" not in [e.name for e in exports()]
    text = (tmp_path / "b" / "toy.txt").read_text()
    assert text == (f"decisions {summary['footholds']['decisions']}\n"
                    f"cells defined {summary['map']['cells_defined']}\n"
                    f"input {summary['provenance']['input_sha256']}\n")
    # The build is the latest one, and BuildDir finds it and its files.
    found = BuildDir.find(None)
    assert found.path == (tmp_path / "b").resolve()
    assert found.has("toy.txt") and found.map_path.is_file()
    assert found.summary() == summary
    assert found.pose_source() == summary["pose_source"]
    assert found.replay_inputs().log_path == short_log
    timing = found.timing()
    assert timing is not None and timing["wall_time_s"] > 0
    # Without the toy export, the same build has every file but the toy's.
    build(short_log, tmp_path / "c")
    names = sorted(p.name for p in (tmp_path / "c").iterdir())
    assert names == sorted(e.name for e in exports())
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == sorted([*names, "toy.txt"])


def test_an_export_that_fails_leaves_no_build(short_log: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    def fail(ctx: ExportContext, path: Path) -> None:
        raise OutputError(f"{path}: cannot write: the toy is broken")

    def nothing(ctx: ExportContext, path: Path) -> None:
        pass

    for writer, message in ((fail, "the toy is broken"), (nothing, "wrote no file")):
        with registered(Export("toy.txt", "fails", writer)), \
                pytest.raises(OutputError, match=message):
            build(short_log, tmp_path / "b")
        assert not (tmp_path / "b").exists()
        assert list(tmp_path.iterdir()) == []  # no temporary directory left behind


def test_export_names_are_unique_plain_file_names() -> None:
    with pytest.raises(ValueError, match="registered already"):
        register(Export("map.aig", "a second map", write_toy))
    with pytest.raises(ValueError, match="registered already"):
        register(Export("timing.json", "a second timing", write_toy))
    for bad in ("sub/toy.txt", ".hidden", "../toy.txt"):
        with pytest.raises(ValueError, match="plain file name"):
            register(Export(bad, "bad", write_toy))
    assert len({e.name for e in exports()}) == len(exports())


def test_docs_list_every_export() -> None:
    text = (DOCS / "pipeline.md").read_text()
    table = " ".join(re.findall(r"^\| (`[^|]+)\|", text, flags=re.M))
    for e in exports():
        assert f"`{e.name}`" in table, e.name
    assert "timing.json" in text and "Adding an export" in text


def test_build_dir_errors_are_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(BuildDirError, match=r"^no build given and no latest build"):
        BuildDir.find(None)
    with pytest.raises(BuildDirError, match="no such build directory$"):
        BuildDir.find(tmp_path / "nope")
    with pytest.raises(BuildDirError, match=r"not a build directory \(no summary.json\)$"):
        BuildDir.find(tmp_path).require_summary()
    (tmp_path / "summary.json").write_text(json.dumps({"log": {"path": "gone.mcap"}}))
    with pytest.raises(BuildDirError, match="the build's log gone.mcap"):
        BuildDir(tmp_path).replay_inputs()
    (tmp_path / "summary.json").write_text("[1, 2]")
    with pytest.raises(BuildDirError, match="expected JSON with"):
        BuildDir(tmp_path).summary()
    assert BuildDir(tmp_path).pose_source() is None and BuildDir(tmp_path).timing() is None
