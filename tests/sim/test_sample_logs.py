"""The shipped sample logs are what their documented commands make, byte for byte."""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import pytest
from click.testing import CliRunner

from aigtool.cli import cli

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def documented_commands() -> dict[str, list[str]]:
    """Return the `aigtool simulate` commands of sample_logs/README.md by output folder."""
    out: dict[str, list[str]] = {}
    for line in (SAMPLES / "README.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("aigtool simulate "):
            args = shlex.split(line)[1:]
            out[Path(args[args.index("-o") + 1]).name] = args
    return out


def tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def sha256_entry(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_dir():
        for f in sorted(p for p in path.rglob("*") if p.is_file()):
            h.update(f.relative_to(path).as_posix().encode() + b"\0")
            h.update(f.read_bytes())
    else:
        h.update(path.read_bytes())
    return h.hexdigest()


def test_readme_documents_both_samples() -> None:
    cmds = documented_commands()
    assert set(cmds) == {"parcours", "outdoor"}
    assert "mcap,ros2,ros1,serial" in cmds["parcours"]
    assert cmds["outdoor"][cmds["outdoor"].index("--outliers") + 1] == "0.3"


def test_outdoor_sample_regenerates_byte_for_byte(tmp_path: Path) -> None:
    args = documented_commands()["outdoor"]
    out = tmp_path / "outdoor"
    args[args.index("-o") + 1] = str(out)
    result = CliRunner().invoke(cli, args + ["--quiet"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    shipped, made = tree(SAMPLES / "outdoor"), tree(out)
    assert sorted(made) == sorted(shipped)
    for name in shipped:
        assert made[name] == shipped[name], f"sample_logs/outdoor/{name} differs"


@pytest.mark.parametrize("folder", ["parcours", "outdoor"])
def test_samples_match_their_sim_json(folder: str) -> None:
    meta = json.loads((SAMPLES / folder / "sim.json").read_text(encoding="utf-8"))
    assert meta["settings"]["terrain"] == folder
    entries = sorted(p.name for p in (SAMPLES / folder).iterdir() if p.name != "sim.json")
    assert entries == sorted(meta["files"])
    for name, digest in meta["files"].items():
        assert sha256_entry(SAMPLES / folder / name) == digest, name


def test_samples_fit_the_size_budget() -> None:
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*") if p.is_file())
    assert total <= 15 * 1024 * 1024
