"""The README's commands run as written, in order, in a fresh directory."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")


def code_block_after(heading: str) -> list[str]:
    """Return the command lines of the first ```sh block after the line starting `heading`."""
    at = README.index(heading)
    m = re.search(r"```sh\n(.*?)```", README[at:], re.S)
    assert m is not None, f"no sh block after {heading!r}"
    return [line.split("#")[0].strip() for line in m.group(1).splitlines() if line.strip()]


def aigtool(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "aigtool", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_the_setup_commands_name_the_virtual_environment_and_ci_runs_the_test_one() -> None:
    main_job = code_block_after("Install and run the main job")
    tests = code_block_after("Install what the tests need")
    assert main_job[0].startswith("scripts/setup.sh && .venv/bin/aigtool build ")
    assert tests == ["scripts/setup.sh test && .venv/bin/python -m pytest -q"]
    assert tests[0] in (REPO / ".ci" / "run").read_text(encoding="utf-8")


def test_the_session_on_a_sample_log_runs_as_written_after_the_setup(tmp_path: Path) -> None:
    for name in ("sample_logs", "tests"):
        (tmp_path / name).symlink_to(REPO / name)
    # The set-up command's main job ran first, in the same directory.
    main_job = code_block_after("Install and run the main job")[0].split("&&")[1]
    words = shlex.split(main_job)
    assert words[0] == ".venv/bin/aigtool"
    done = aigtool(words[1:], tmp_path)
    assert done.returncode == 0, done.stderr
    session = code_block_after("A session on a sample log")
    assert len(session) >= 4
    for line in session:
        words = shlex.split(line)
        assert words[0] == "aigtool", line
        done = aigtool(words[1:], tmp_path)
        assert done.returncode == 0, f"{line}\n{done.stdout}\n{done.stderr}"


@pytest.mark.parametrize("command", ["build", "live"])
def test_the_commands_the_readme_says_take_rules_do(command: str) -> None:
    assert "`build` and `live` also\ntake `--rules FILE`" in README
    done = aigtool([command, "--help"], REPO)
    assert "--rules" in done.stdout
