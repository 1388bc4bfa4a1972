"""A failure to record aigtool-out/latest is a warning, never a failed build (issue 10 item 4)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))
LOG = REPO / "sample_logs" / "parcours" / "parcours.serial"


def build(cwd: Path, out: bytes) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run([*(os.fsencode(a) for a in AIGTOOL), b"build", os.fsencode(LOG),
                           b"-o", out, b"--quiet"], cwd=cwd, env=ENV, capture_output=True)


def test_an_unwritable_latest_is_a_warning_and_the_build_succeeds(tmp_path: Path) -> None:
    (tmp_path / "aigtool-out").write_text("not a directory\n")  # root ignores modes
    r = build(tmp_path, b"o")
    assert r.returncode == 0, r.stderr.decode()
    assert (tmp_path / "o" / "summary.json").is_file()
    err = r.stderr.decode().strip().splitlines()
    assert len(err) == 1 and err[0].startswith("aigtool: warning: aigtool-out/latest"), err
    assert b"Traceback" not in r.stderr


def test_a_path_that_is_not_utf8_is_a_warning_and_leaves_no_tmp(tmp_path: Path) -> None:
    r = build(tmp_path, b"out-\xff")
    assert r.returncode == 0, r.stderr.decode(errors="replace")
    assert b"Traceback" not in r.stderr
    assert b"warning" in r.stderr and b"UTF-8" in r.stderr
    assert not (tmp_path / "aigtool-out" / "latest.tmp").exists()
    assert os.path.isfile(os.path.join(os.fsencode(tmp_path), b"out-\xff", b"summary.json"))
