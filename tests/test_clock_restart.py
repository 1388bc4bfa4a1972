"""A restart of the robot's clock starts a new segment; drops are printed (issue 10 item 8)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from aigtool.ingest.order import CLOCK_RESTART_NS, OrderCounts, RecordOrder, sorted_records
from aigtool.ingest.records import Imu

REPO = Path(__file__).resolve().parents[1]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))
CAPTURE = REPO / "sample_logs" / "parcours" / "parcours.serial"


def imu(t: int) -> Imu:
    return Imu(t, "imu", None, np.zeros(3), np.array([0.0, 0.0, 9.81]))


def test_a_restarted_clock_starts_a_new_segment_live_and_offline_alike() -> None:
    stamps = [10**9 * k for k in range(20, 31)] + [10**9 * k for k in range(1, 6)]
    recs = [imu(t) for t in stamps]
    counts = OrderCounts()
    out, late = sorted_records(recs, 0, CLOCK_RESTART_NS, counts)
    assert late == 0 and counts.restarts == 1 and len(out) == len(recs)
    t = [r.t_ns for r in out]
    assert t == sorted(t) and len(set(t)) == len(t)   # one time axis, nothing dropped
    order = RecordOrder(0, CLOCK_RESTART_NS)
    live = []
    for r in [imu(t) for t in stamps]:
        order.push(r)
        live += [x.t_ns for x, _ in order.ready()]
    live += [x.t_ns for x, _ in order.drain()]
    assert live == t and order.restarts == 1


def test_a_capture_whose_clock_restarts_is_built_whole_and_says_so(tmp_path: Path) -> None:
    twice = tmp_path / "twice.serial"
    twice.write_bytes(CAPTURE.read_bytes() * 2)
    r = subprocess.run([*AIGTOOL, "build", str(twice), "-o", str(tmp_path / "o")],
                       cwd=tmp_path, env=ENV, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "1 restart(s) of the robot's clock" in r.stdout, r.stdout
    import json
    log = json.loads((tmp_path / "o" / "summary.json").read_text())["log"]
    assert log["late_records_dropped"] == 0 and log["clock_restarts"] == 1


def test_stamps_no_clock_gives_are_refused_as_a_defect_without_a_warning(tmp_path: Path) -> None:
    import dataclasses

    from aigtool.ingest.serial import decode_bytes
    from aigtool.ingest.serial.encode import encode_records

    recs = decode_bytes(CAPTURE.read_bytes())[0][:3000]
    stamps = sorted({r.t_ns for r in recs})
    bad = set(stamps[5::40])
    damaged = [dataclasses.replace(r, t_ns=-2**63) if r.t_ns in bad else r for r in recs]
    cap = tmp_path / "bad.serial"
    cap.write_bytes(encode_records(damaged))
    n_bad = sum(r.t_ns in bad for r in recs)
    env = dict(ENV, PYTHONWARNINGS="error::RuntimeWarning")
    r = subprocess.run([*AIGTOOL, "build", str(cap), "-o", str(tmp_path / "o")], cwd=tmp_path,
                       env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Warning" not in r.stderr, r.stderr
    assert f"{n_bad} records refused: time stamp" in r.stdout, r.stdout
