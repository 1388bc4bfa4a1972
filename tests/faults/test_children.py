"""Forked children die with their parent and write nothing afterwards (issue 10, item 2).

Real processes: ``build``'s PNG worker and ``live``'s snapshot child are found in /proc as
children of the command, the command is killed, and the child must be gone soon after (polled,
whatever the machine's speed), with no file appearing in the output afterwards.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


def wait_for(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def _stat(pid: int) -> tuple[str, int] | None:
    """Return (state, parent pid) of `pid`, or None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None and st[1] == pid:
                out.append(int(entry.name))
    return out


def gone(pid: int) -> bool:
    st = _stat(pid)
    return st is None or st[0] in ("Z", "X")


def children_seen(proc: subprocess.Popen, what: str) -> list[int]:
    """Return the children of `proc` as soon as it has any (polled); it must not end first."""
    kids: list[int] = []

    def seen() -> bool:
        kids[:] = children_of(proc.pid)
        return bool(kids) or proc.poll() is not None

    wait_for(seen, 120, what)
    assert kids, f"the process ended before {what} was seen"
    return kids


def wait_gone(kids: list[int], what: str) -> None:
    """Wait (polled, 10 s at most each) until every pid of `kids` is gone."""
    for k in kids:
        wait_for(lambda k=k: gone(k), 10, f"{what} {k} to die with its parent")


@contextlib.contextmanager
def virtual_robot(cwd: Path) -> Iterator[str]:
    """Return the port of a virtual robot walking for 60 s at 4x (stopped on leaving)."""
    robot = subprocess.Popen([*AIGTOOL, "simulate", "--serial", "--terrain", "parcours",
                              "--duration", "60", "--speed", "4"],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                             env=ENV, cwd=cwd)
    try:
        assert robot.stdout is not None
        yield robot.stdout.readline().strip()
    finally:
        robot.send_signal(signal.SIGINT)
        robot.wait(timeout=30)


def listing(d: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in d.iterdir() if not p.name.startswith(".")} \
        if d.is_dir() else {}


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_the_png_worker_of_build_dies_with_the_build(tmp_path: Path, sig: int) -> None:
    log = REPO / "sample_logs" / "parcours" / "parcours.mcap"
    proc = subprocess.Popen([*AIGTOOL, "build", str(log), "-o", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=ENV,
                            cwd=tmp_path)
    kids = children_seen(proc, "the PNG worker")
    proc.send_signal(sig)
    proc.wait(timeout=60)
    wait_gone(kids, "the PNG worker")
    # nothing holds the caller's stdout any more: reading it ends
    assert proc.stdout is not None
    proc.stdout.read()


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_the_snapshot_child_of_live_dies_with_live_and_writes_nothing(tmp_path: Path,
                                                                     sig: int) -> None:
    with virtual_robot(tmp_path) as port:
        out = tmp_path / "out"
        live = subprocess.Popen([*AIGTOOL, "live", "--port", port, "-o", str(out),
                                 "--snapshot-every", "0.2"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
                                cwd=tmp_path)
        kids = children_seen(live, "a snapshot child")
        live.send_signal(sig)
        if sig == signal.SIGTERM:
            live.send_signal(sig)  # a second SIGTERM: live must still not leave the child
        live.wait(timeout=120)
        before = listing(out)
        wait_gone(kids, "the snapshot child")
        if sig == signal.SIGKILL:
            time.sleep(0.5)  # a surviving writer would rename its files in meanwhile
            assert listing(out) == before


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")
def test_a_second_sigterm_to_live_still_writes_the_final_outputs(tmp_path: Path) -> None:
    with virtual_robot(tmp_path) as port:
        out = tmp_path / "out"
        err = tmp_path / "live.err"
        live = subprocess.Popen([*AIGTOOL, "live", "--port", port, "-o", str(out),
                                 "--snapshot-every", "0"],
                                stdout=subprocess.DEVNULL, stderr=err.open("w"), env=ENV,
                                cwd=tmp_path)
        capture = out / "capture.serial"
        wait_for(lambda: capture.exists() and capture.stat().st_size > 20_000, 120,
                 "the capture to grow")
        live.send_signal(signal.SIGTERM)
        # the second one arrives while the final outputs are written (the loop notices the
        # first within 50 ms); before, it killed live there
        time.sleep(0.3)
        live.send_signal(signal.SIGTERM)
        live.wait(timeout=120)
        assert live.returncode == 0, err.read_text()
        for name in ("summary.json", "map.aig", "decisions.csv", "elevation.png"):
            assert (out / name).is_file(), (name, err.read_text())
