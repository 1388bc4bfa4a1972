"""Errors say their cause (issue 10 item 10): frames decoded, bytes skipped, port lost."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from aigtool.ingest.serial.encode import encode_raw_frame

REPO = Path(__file__).resolve().parents[2]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))


def test_a_capture_of_only_version_2_frames_says_so(tmp_path: Path) -> None:
    cap = tmp_path / "v2.serial"
    cap.write_bytes(b"".join(encode_raw_frame(1, 10**9 + i * 10**7, bytes(40), version=2)
                             for i in range(50)))
    r = subprocess.run([*AIGTOOL, "build", str(cap), "-o", str(tmp_path / "o")], cwd=tmp_path,
                       env=ENV, capture_output=True, text=True)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert "0 frames decoded" in last and "50 frames of an unknown type or protocol version" \
        in last, last


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")
def test_live_on_random_bytes_then_a_hang_up_names_both_causes(tmp_path: Path) -> None:
    from aigtool.sim.stream import open_pty

    master, port = open_pty()
    err = tmp_path / "live.err"
    live = subprocess.Popen([*AIGTOOL, "live", "--port", port, "-o", str(tmp_path / "o"),
                             "--reconnect", "0.5", "--snapshot-every", "0",
                             "--timing", str(tmp_path / "timing.csv")],
                            stdout=subprocess.DEVNULL, stderr=err.open("w"), env=ENV,
                            cwd=tmp_path)
    try:
        timing = tmp_path / "timing.csv"   # created once live has the port open for good
        t0 = time.monotonic()
        while not timing.exists():
            assert live.poll() is None and time.monotonic() - t0 < 120, err.read_text()
            time.sleep(0.05)
        junk = np.random.default_rng(3).integers(0, 256, 5000, dtype=np.uint8).tobytes()
        junk = junk.replace(b"\xa5", b"\x00")  # no sync byte: nothing but skipped bytes
        os.set_blocking(master, True)
        os.write(master, junk)
        time.sleep(0.5)
    finally:
        os.close(master)  # the hang-up
    rc = live.wait(timeout=120)
    last = err.read_text().strip().splitlines()[-1]
    assert rc == 1, last
    assert "0 frames decoded" in last and "bytes skipped" in last, last
    assert port in last and "lost" in last, last
