"""The build's PNG maps drawn two at once: the same bytes, and every failure drawn here instead.

``MapPictures``' worker forks a child for the second map (``draw_pictures_in_parallel``). Each
test records which process drew which map (a wrapper of ``draw_pictures`` that appends
``pid name`` to a file), so that a test whose parallel path silently fell back fails.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aigtool.report import pictures as pics

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")

DRAW = pics.draw_pictures  # the real one, before any test wraps it


def jobs(bad: str = "") -> list[pics.PictureJob]:
    """The two maps of a small raster (holes, weak cells, a path); `bad` breaks one job."""
    rng = np.random.default_rng(7)
    elev = rng.normal(0.1, 0.05, (40, 30))
    elev[:8] = np.nan
    cred = rng.uniform(0.0, 1.0, (40, 30))
    path = np.c_[np.linspace(2.5, 5.5, 50), np.linspace(-0.5, 1.5, 50)]
    out: list[pics.PictureJob] = []
    for kind in ("elevation", "credibility"):
        kw: dict[str, Any] = {"elevation_m": elev, "cred": cred, "origin_xy_m": (2.0, -1.0),
                              "resolution_m": 0.1, "cred_min": 0.25, "path_xy_m": path,
                              "title": f"{kind}: test", "frame": "odom"}
        if kind == bad:
            kw["cred"] = np.zeros((3, 3))  # shape mismatch: map_png raises ValueError
        out.append((f"{kind}.png", kind, kw))
    return out


def recording(log: Path) -> Callable[[Sequence[pics.PictureJob]], list[tuple[str, bytes]]]:
    def draw(js: Sequence[pics.PictureJob]) -> list[tuple[str, bytes]]:
        out = DRAW(js)
        with log.open("a") as f:
            for name, _, _ in js:
                f.write(f"{os.getpid()} {name}\n")
        return out
    return draw


def drawers(log: Path) -> dict[str, int]:
    """Return the pid that drew each picture (one line per picture, none drawn twice)."""
    lines = [line.split() for line in log.read_text().splitlines()]
    names = [name for _, name in lines]
    assert len(names) == len(set(names)), lines
    return {name: int(pid) for pid, name in lines}


def worker_result(js: Sequence[pics.PictureJob]) -> list[tuple[str, bytes]]:
    pictures = pics.MapPictures()
    assert pictures._pool is not None
    try:
        pictures.draw(js)
        return pictures.result()
    finally:
        pictures.close()


def test_two_maps_drawn_at_once_are_the_bytes_drawn_one_after_the_other(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    expected = DRAW(jobs())
    log = tmp_path / "drawn.txt"
    monkeypatch.setattr(pics, "draw_pictures", recording(log))
    assert worker_result(jobs()) == expected
    who = drawers(log)
    assert set(who) == {"elevation.png", "credibility.png"}
    # two processes, neither of them this one
    assert who["elevation.png"] != who["credibility.png"]
    assert os.getpid() not in who.values()


def _exit_3(js: Any, fd: int) -> None:
    os._exit(3)


def _killed(js: Any, fd: int) -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _garbage(js: Any, fd: int) -> None:
    os.write(fd, b"not a pickle")
    os._exit(0)


def _half(js: Any, fd: int) -> None:
    import pickle

    data = pickle.dumps(DRAW(js))
    os.write(fd, data[: len(data) // 2])
    os._exit(0)


@pytest.mark.parametrize("child", [_exit_3, _killed, _garbage, _half])
def test_a_failed_drawing_child_leaves_its_map_to_the_worker(
        child: Callable[..., None], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    expected = DRAW(jobs())
    log = tmp_path / "drawn.txt"
    monkeypatch.setattr(pics, "draw_pictures", recording(log))
    monkeypatch.setattr(pics, "_draw_in_child", child)
    assert worker_result(jobs()) == expected
    who = drawers(log)
    assert set(who) == {"elevation.png", "credibility.png"}
    assert who["elevation.png"] == who["credibility.png"] != os.getpid()  # the worker drew both


@pytest.mark.parametrize("bad", ["elevation", "credibility"])
def test_an_error_in_either_map_comes_back_from_the_worker(bad: str) -> None:
    pictures = pics.MapPictures()
    try:
        pictures.draw(jobs(bad))
        with pytest.raises(ValueError, match="cred"):
            pictures.result()
        # the worker is still usable: the child of the failed draw is gone, not a zombie in it
        pictures.draw(jobs())
        assert pictures.result() == DRAW(jobs())
    finally:
        pictures.close()


def test_a_dead_worker_leaves_the_maps_to_this_process(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    expected = DRAW(jobs())
    pictures = pics.MapPictures()
    try:
        (pid,) = pictures._pool._processes
        os.kill(pid, signal.SIGKILL)
        t0 = time.monotonic()
        while Path(f"/proc/{pid}").exists() and time.monotonic() - t0 < 60:
            if Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] == "Z":
                break
            time.sleep(0.02)
        log = tmp_path / "drawn.txt"
        monkeypatch.setattr(pics, "draw_pictures", recording(log))
        pictures.draw(jobs())
        assert pictures.result() == expected
        assert set(drawers(log).values()) == {os.getpid()}
    finally:
        pictures.close()


def test_a_process_with_threads_draws_both_maps_itself(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    # forking a process with threads can copy a held lock into the child: never done
    log = tmp_path / "drawn.txt"
    monkeypatch.setattr(pics, "draw_pictures", recording(log))
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert pics.draw_pictures_in_parallel(jobs()) == DRAW(jobs())
    finally:
        stop.set()
        other.join()
    assert set(drawers(log).values()) == {os.getpid()}


def _hang(js: Any, fd: int) -> None:
    Path(os.environ["AIGTOOL_TEST_CHILD_PID"]).write_text(str(os.getpid()))
    while True:
        time.sleep(1)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_the_drawing_child_dies_with_the_worker(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    pid_file = tmp_path / "child.pid"
    monkeypatch.setenv("AIGTOOL_TEST_CHILD_PID", str(pid_file))
    monkeypatch.setattr(pics, "_draw_in_child", _hang)
    pictures = pics.MapPictures()
    try:
        (worker,) = pictures._pool._processes
        pictures.draw(jobs())
        t0 = time.monotonic()
        while not (pid_file.exists() and pid_file.read_text()):
            assert time.monotonic() - t0 < 120, "the drawing child never started"
            time.sleep(0.02)
        child = int(pid_file.read_text())
        os.kill(worker, signal.SIGKILL)
        t0 = time.monotonic()
        while True:
            try:
                state = Path(f"/proc/{child}/stat").read_text().split(") ")[1][0]
            except OSError:
                break
            if state in "ZX":
                break
            assert time.monotonic() - t0 < 60, "the drawing child outlived the worker"
            time.sleep(0.02)
        # the build then draws the maps itself
        assert pictures.result() == DRAW(jobs())
    finally:
        pictures.close()


def test_on_one_core_the_worker_draws_both_maps_itself(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "drawn.txt"
    monkeypatch.setattr(pics, "draw_pictures", recording(log))
    monkeypatch.setattr(pics, "_cores", lambda: 1)
    assert worker_result(jobs()) == DRAW(jobs())
    who = drawers(log)
    assert who["elevation.png"] == who["credibility.png"] != os.getpid()
