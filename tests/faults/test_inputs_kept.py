"""No command deletes or overwrites its input, with or without --force (docs/pipeline.md)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import shutil
from pathlib import Path

import pytest

from aigtool.cli import main
from aigtool.errors import OutputError
from aigtool.report.files import (
    atomic_output_dir,
    check_replaceable,
    protected_inputs,
    write_bytes_atomic,
)

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_logs" / "parcours"


def tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted([path] if path.is_file() else path.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(path.parent)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def run(*args: str) -> tuple[int, str]:
    """Run the CLI as the `aigtool` entry point does; return the exit code and stdout+stderr."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue() + err.getvalue()


def test_build_into_the_ros2_bag_it_reads_is_refused_and_the_bag_kept(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    shutil.copytree(SAMPLES / "parcours_ros2", bag)
    before = tree_digest(bag)
    code, out = run("build", str(bag), "-o", str(bag), "--force", "--quiet")
    assert code != 0
    assert "refusing to replace" in out and "holds the input" in out
    assert len(out.strip().splitlines()) == 1, out
    assert tree_digest(bag) == before


def test_build_of_a_capture_into_its_own_folder_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "session"
    folder.mkdir()
    shutil.copy(SAMPLES / "parcours.serial", folder / "capture.serial")
    (folder / "notes.txt").write_text("keep me\n")
    before = tree_digest(folder)
    code, out = run("build", str(folder / "capture.serial"), "-o", str(folder), "--force", "-q")
    assert code != 0 and "holds the input" in out
    assert tree_digest(folder) == before


def test_build_into_a_folder_above_the_log_is_refused(tmp_path: Path) -> None:
    deep = tmp_path / "a" / "b"
    deep.mkdir(parents=True)
    shutil.copy(SAMPLES / "parcours.serial", deep / "x.serial")
    code, out = run("build", str(deep / "x.serial"), "-o", str(tmp_path / "a"), "--force", "-q")
    assert code != 0 and "holds the input" in out
    assert (deep / "x.serial").is_file()


def test_build_refuses_through_a_symbolic_link(tmp_path: Path) -> None:
    real = tmp_path / "real"
    real.mkdir()
    shutil.copy(SAMPLES / "parcours.serial", real / "x.serial")
    link = tmp_path / "link"
    link.symlink_to(real)
    code, out = run("build", str(real / "x.serial"), "-o", str(link), "--force", "-q")
    assert code != 0 and "holds the input" in out
    assert (real / "x.serial").is_file()


def test_build_refuses_to_replace_the_folder_holding_its_config(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "my.toml").write_text("")
    code, text = run("build", str(SAMPLES / "parcours.serial"), "-o", str(out), "--force", "-q",
                     "--config", str(out / "my.toml"))
    assert code != 0 and "my.toml" in text
    assert (out / "my.toml").is_file()


def test_build_refuses_to_replace_the_working_directory(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / "work"
    work.mkdir()
    (work / "precious.txt").write_text("x")
    monkeypatch.chdir(work)
    code, out = run("build", str(SAMPLES / "parcours.serial"), "-o", ".", "--force", "-q")
    assert code != 0 and "working directory" in out
    assert (work / "precious.txt").is_file()


def test_build_with_force_still_replaces_an_ordinary_old_build(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "stale").write_text("old")
    code, text = run("build", str(SAMPLES / "parcours.serial"), "-o", str(out), "--force", "-q")
    assert code == 0, text
    assert not (out / "stale").exists() and (out / "map.aig").is_file()


def test_simulate_refuses_to_replace_the_folder_holding_its_config(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    out.mkdir()
    (out / "sim.toml").write_text("")
    code, text = run("simulate", "--terrain", "flat", "--duration", "2", "--format", "serial",
                     "-o", str(out), "--force", "--config", str(out / "sim.toml"))
    assert code != 0 and "holds the input" in text
    assert (out / "sim.toml").is_file()


def test_footholds_output_never_overwrites_its_config(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("")
    build = tmp_path / "b"
    assert run("build", str(SAMPLES / "parcours.serial"), "-o", str(build), "-q")[0] == 0
    code, text = run("footholds", "--build", str(build), "--config", str(cfg), "-o", str(cfg),
                     "--format", "csv", "--force")
    assert code != 0 and "refusing to overwrite an input" in text
    assert cfg.read_text() == ""


def test_the_primitives_refuse_inside_the_block_and_not_after_it(tmp_path: Path) -> None:
    log = tmp_path / "d" / "log.mcap"
    log.parent.mkdir()
    log.write_bytes(b"x")
    with protected_inputs(log):
        with pytest.raises(OutputError, match="holds the input"):
            with atomic_output_dir(log.parent, force=True):
                pass
        with pytest.raises(OutputError, match="an input"):
            write_bytes_atomic(log, b"y", force=True)
        with pytest.raises(OutputError):
            check_replaceable(tmp_path, directory=True)
        check_replaceable(tmp_path / "elsewhere", directory=True)
    assert log.read_bytes() == b"x"
    with atomic_output_dir(log.parent, force=True) as tmp:
        (tmp / "new").write_bytes(b"")
    assert not log.exists() and (log.parent / "new").exists()


def test_live_refuses_an_output_folder_holding_its_config(tmp_path: Path) -> None:
    out = tmp_path / "live"
    out.mkdir()
    (out / "c.toml").write_text("")
    code, text = run("live", "--port", os.devnull, "-o", str(out), "--force", "-q",
                     "--config", str(out / "c.toml"))
    assert code != 0 and "holds the input" in text
    assert (out / "c.toml").is_file()
