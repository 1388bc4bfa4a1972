"""A build made with a relative log path replays from any directory (issue 10 item 15)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))


def test_footholds_replays_a_build_made_from_another_directory(tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(REPO / "sample_logs" / "parcours" / "parcours.serial", work / "p.serial")
    subprocess.run([*AIGTOOL, "build", "p.serial", "-o", "b", "--quiet"], cwd=work, env=ENV,
                   check=True, capture_output=True)
    log = json.loads((work / "b" / "summary.json").read_text())["log"]
    assert log["path"] == "p.serial"
    assert log["absolute_path"] == str(work / "p.serial")
    r = subprocess.run([*AIGTOOL, "footholds", "--build", str(work / "b"), "--format", "json",
                        "--cred-min", "0.5"], cwd=tmp_path, env=ENV, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
