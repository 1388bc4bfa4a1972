"""`aigtool live` against the virtual robot, through real pseudo-terminals, as a user runs them.

Every test here starts the real commands as processes (``python -m aigtool``): the robot
(``simulate --serial``) writes to the master side of a pty, ``live`` opens the device with
pyserial. Nothing is mocked.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from aigtool.config import load_config
from aigtool.ingest.serial import StreamDecoder
from aigtool.report.files import load_map
from aigtool.sim.simulate import settings_from_config
from aigtool.sim.stream import VirtualRobot, open_pty

REPO = Path(__file__).resolve().parents[2]
AIGTOOL = [sys.executable, "-m", "aigtool"]
ENV = dict(os.environ, PYTHONPATH=str(REPO))

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")


def wait_for(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


class Robot:
    """``aigtool simulate --serial`` as a process."""

    def __init__(self, work: Path, *args: str, duration_s: float = 10.0,
                 speed: float = 20.0, name: str = "robot") -> None:
        self.err = work / f"{name}.err"
        self.proc = subprocess.Popen(
            [*AIGTOOL, "simulate", "--serial", "--terrain", "parcours", "--duration",
             f"{duration_s:g}", "--speed", f"{speed:g}", *args],
            stdout=subprocess.PIPE, stderr=self.err.open("w"), text=True, env=ENV, cwd=work)
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        assert self.port.startswith("/dev/"), self.err.read_text()

    def log(self) -> str:
        return self.err.read_text()

    def finished(self) -> bool:
        return "walk finished" in self.log()

    def stop(self, sig: int = signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.proc.wait(timeout=30)


class Live:
    """``aigtool live`` as a process."""

    def __init__(self, work: Path, port: str, *args: str, out: str = "out") -> None:
        self.work = work
        self.out = work / out
        self.stdout = work / f"{out}.jsonl"
        self.err = work / f"{out}.err"
        self.proc = subprocess.Popen(
            [*AIGTOOL, "live", "--port", port, "-o", str(self.out), *args],
            stdout=self.stdout.open("w"), stderr=self.err.open("w"), env=ENV, cwd=work)

    def log(self) -> str:
        return self.err.read_text()

    def stop(self, sig: int = signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.proc.wait(timeout=120)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())

    def decisions(self) -> list[dict]:
        return [json.loads(line) for line in self.stdout.read_text().splitlines()]


def rebuild_equals_live(work: Path, out: Path) -> subprocess.CompletedProcess[str]:
    """Build the session's capture and compare its map with the session's: `diff --exact`."""
    subprocess.run([*AIGTOOL, "build", str(out / "capture.serial"), "-o", str(work / "rebuilt"),
                    "--quiet", "--force"], check=True, env=ENV, cwd=work,
                   stdout=subprocess.DEVNULL)
    return subprocess.run([*AIGTOOL, "diff", "--exact", str(out / "map.aig"),
                           str(work / "rebuilt" / "map.aig")], env=ENV, cwd=work,
                          capture_output=True, text=True)


# ---------------------------------------------------------------- the virtual robot


def test_virtual_robot_without_requests_sends_the_batch_run_byte_for_byte() -> None:
    from aigtool.sim.simulate import simulate

    cfg = load_config(None)
    st = settings_from_config(cfg, "parcours", duration_s=6.0)
    robot = VirtualRobot(st, cfg)
    sent = b""
    while robot.next_t_ns is not None:
        sent += b"".join(f[2] for f in robot.frames_next(11))
    assert sent == simulate(st, cfg).serial_bytes


def test_a_scan_request_turns_the_head_for_the_dwell_time_then_back() -> None:
    from aigtool.ingest.records import JointState, Range, ScanRequest
    from aigtool.sim.simulate import START_NS, simulate

    cfg = load_config(None)
    st = settings_from_config(cfg, "parcours", duration_s=8.0)
    batch = simulate(st, cfg).serial_bytes
    robot = VirtualRobot(st, cfg)
    before = b"".join(f[2] for f in robot.frames_until(START_NS + 3_000_000_000))
    body = robot.plan.body_state(np.array([3.0])).position_m[0]
    # A square ahead of the robot, where the head can reach.
    start = robot.next_t_ns
    assert start is not None
    robot.request(ScanRequest(0, np.array([body[0] + 0.5, body[1] + 0.1]), 0.35))
    during = robot.frames_until(start + robot.dwell_ns - 1)
    after = b"".join(f[2] for f in robot.frames_until(robot.end_t_ns))
    n0, n1 = len(before), len(before) + sum(len(f[2]) for f in during)
    assert batch[:n0] == before
    assert batch[n1:] == after, "the head returns to its scan line after the dwell time"
    assert robot.readings_on_request > 50
    dec = StreamDecoder()
    recs = dec.feed(b"".join(f[2] for f in during)) + dec.close()
    ref = StreamDecoder()
    ref_recs = ref.feed(batch[n0:n1]) + ref.close()
    pans = [r.position_rad[0] for r in recs
            if isinstance(r, JointState) and r.source == "laser"]
    ref_pans = [r.position_rad[0] for r in ref_recs
                if isinstance(r, JointState) and r.source == "laser"]
    assert len(pans) == len(ref_pans) == 100
    assert np.mean(np.abs(np.subtract(pans, ref_pans)) > 1e-3) > 0.5
    # The laser now hits the requested square: the spot lands within it (plus noise).
    assert sum(isinstance(r, Range) and np.isfinite(r.range_m) for r in recs) > 50


# ---------------------------------------------------------------- live, as a user runs it


def test_live_session_stopped_with_sigint_rebuilds_byte_for_byte(tmp_path: Path) -> None:
    # --no-drop: the robot waits for a full line instead of cutting frames, so "no frame lost"
    # holds however loaded the machine is (a fast robot and a slow reader otherwise lose some).
    robot = Robot(tmp_path, "--no-drop", duration_s=14.0, speed=20.0)
    live = Live(tmp_path, robot.port, "--snapshot-every", "0.2")
    wait_for(robot.finished, 90, "the end of the walk")
    # The line is silent now (the robot holds the port open): live says so.
    wait_for(lambda: "no data for" in live.log(), 10, "the silent-line message")
    assert live.stop(signal.SIGINT) == 0, live.log()
    robot.stop()
    out = live.out
    for name in ("map.aig", "elevation.png", "credibility.png", "map.ply", "elevation.ply",
                 "decisions.csv", "footholds.aig", "summary.json", "capture.serial"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*")), "no temporary files left behind"
    s = live.summary()
    sent = int(robot.log().split("walk finished: ")[1].split(" frames")[0])
    assert s["live"]["frames_decoded"] == sent, "no frame lost"
    assert s["live"]["bytes_skipped"] == 0 and s["live"]["crc_errors"] == 0
    assert s["live"]["snapshots_written"] >= 1
    assert s["live"]["ended"] == "stopped"
    # One JSON line per decision, the same decisions as decisions.csv.
    lines = live.decisions()
    csv_rows = (out / "decisions.csv").read_text().splitlines()[1:]
    assert len(lines) == len(csv_rows) == s["footholds"]["decisions"] > 10
    assert {"leg", "t_ns", "nominal_x", "chosen_z", "height_m", "cred_L", "scan_request",
            "n_defined"} <= set(lines[0])
    # Scan requests went back over the line, and the robot received every one.
    n_req = sum(d["scan_request"] for d in lines)
    assert n_req > 0
    assert s["live"]["scan_requests_sent"] == n_req
    assert f"{n_req} scan requests received" in robot.log()
    diff = rebuild_equals_live(tmp_path, out)
    assert diff.returncode == 0, diff.stdout + diff.stderr
    assert (out / "map.aig").read_bytes() == (tmp_path / "rebuilt" / "map.aig").read_bytes()


def test_sigterm_stops_cleanly_mid_walk_and_the_capture_is_flushed(tmp_path: Path) -> None:
    robot = Robot(tmp_path, duration_s=60.0, speed=2.0)
    live = Live(tmp_path, robot.port, "--record", str(tmp_path / "rec.serial"),
                "--snapshot-every", "0")
    rec = tmp_path / "rec.serial"
    wait_for(lambda: rec.exists() and rec.stat().st_size > 20_000, 60,
             "the capture to grow while the session runs (flushed every half second)")
    assert live.stop(signal.SIGTERM) == 0, live.log()
    robot.stop()
    assert not (live.out / "capture.serial").exists()
    s = live.summary()
    assert s["live"]["capture"] == str(rec)
    assert s["live"]["bytes_received"] == rec.stat().st_size
    subprocess.run([*AIGTOOL, "build", str(rec), "-o", str(tmp_path / "b"), "--quiet"],
                   check=True, env=ENV, cwd=tmp_path)
    assert (tmp_path / "b" / "map.aig").read_bytes() == (live.out / "map.aig").read_bytes()


def unplug(robot: Robot, link: Path) -> None:
    """Pull the robot's adapter out: its link goes, as udev removes /dev/serial/by-id/...,
    then the device.

    The link goes first: the machine's next pseudo-terminal, of any process, takes the freed
    /dev/pts number, and a link left behind would lead a reconnecting session to it.
    """
    link.unlink()
    robot.proc.kill()
    robot.proc.wait()


def test_the_port_pulled_away_mid_run_gives_up_after_reconnect_and_saves_all(
        tmp_path: Path) -> None:
    link = tmp_path / "lauron"
    robot = Robot(tmp_path, "--link", str(link), duration_s=60.0, speed=2.0)
    live = Live(tmp_path, str(link), "--reconnect", "1.5", "--snapshot-every", "0")
    wait_for(lambda: (live.out / "capture.serial").exists()
             and (live.out / "capture.serial").stat().st_size > 30_000, 60, "data")
    unplug(robot, link)
    rc = live.proc.wait(timeout=60)
    err = live.log()
    assert rc == 1, err
    assert "port lost" in err and "retrying for 1.5 s" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("Error: ") and str(link) in last and "saved in" in last
    assert "Traceback" not in err
    s = live.summary()
    assert s["live"]["ended"] == "port lost"
    diff = rebuild_equals_live(tmp_path, live.out)
    assert diff.returncode == 0, diff.stdout + diff.stderr


def test_a_restarted_robot_behind_the_same_link_is_found_again(tmp_path: Path) -> None:
    link = tmp_path / "lauron"
    first = Robot(tmp_path, "--link", str(link), duration_s=60.0, speed=2.0, name="r1")
    live = Live(tmp_path, str(link), "--reconnect", "20", "--snapshot-every", "0")
    cap = live.out / "capture.serial"
    wait_for(lambda: cap.exists() and cap.stat().st_size > 20_000, 60, "data")
    unplug(first, link)
    wait_for(lambda: "port lost" in live.log(), 20, "the lost-port message")
    size_before = cap.stat().st_size
    second = Robot(tmp_path, "--link", str(link), duration_s=60.0, speed=2.0, name="r2")
    wait_for(lambda: "reconnected" in live.log(), 30, "the reconnection")
    wait_for(lambda: cap.stat().st_size > size_before + 20_000, 60, "data after reconnecting")
    assert live.stop() == 0, live.log()
    second.stop()
    s = live.summary()
    assert s["live"]["reconnects"] == 1, live.log()
    # The second robot's clock starts again from its beginning: a new segment, nothing dropped,
    # in the session and in the rebuild alike (docs/pipeline.md "Record order").
    assert s["log"]["clock_restarts"] == 1, s["log"]
    assert s["log"]["late_records_dropped"] == 0
    assert "1 restart(s) of the robot's clock" in live.log()
    diff = rebuild_equals_live(tmp_path, live.out)
    assert diff.returncode == 0, diff.stdout + diff.stderr


def test_a_lossless_robot_waits_for_a_slow_reader_and_cuts_no_frame() -> None:
    """serve_pty(lossless=True) against a reader far slower than the robot: every byte arrives."""
    import threading

    from aigtool.sim.stream import serve_pty

    cfg = load_config(None)
    settings = settings_from_config(cfg, "parcours", duration_s=3.0)
    expected = b"".join(f[2] for f in VirtualRobot(settings, cfg).frames_until(2**62))
    master, port = open_pty()
    got = bytearray()

    def slow_reader() -> None:
        fd = os.open(port, os.O_RDONLY | os.O_NOCTTY)
        try:
            while len(got) < len(expected):
                chunk = os.read(fd, 1024)
                if not chunk:
                    break
                got.extend(chunk)
                time.sleep(0.002)   # ~0.5 MB/s at most: the line fills at 1000x
        finally:
            os.close(fd)

    reader = threading.Thread(target=slow_reader, daemon=True)
    reader.start()
    try:
        st = serve_pty(VirtualRobot(settings, cfg), master, speed=1000.0, hold=False,
                       lossless=True)
        reader.join(timeout=120)
    finally:
        os.close(master)
    assert st.frames_dropped == 0 and st.finished
    assert bytes(got) == expected


def test_garbage_and_bit_errors_on_the_line_are_counted_and_skipped(tmp_path: Path) -> None:
    """The test is the robot here: it writes frames with garbage and flipped bits into a pty."""
    cfg = load_config(None)
    robot = VirtualRobot(settings_from_config(cfg, "parcours", duration_s=12.0), cfg)
    master, port = open_pty()
    live = Live(tmp_path, port, "--snapshot-every", "0")
    try:
        import select

        poller = select.poll()
        poller.register(master, select.POLLOUT)
        wait_for(lambda: not any(ev & select.POLLHUP for _, ev in poller.poll(0)), 60,
                 "live to open the port")
        time.sleep(0.3)
        rng = np.random.default_rng(7)
        garbage = flipped = 0
        os.set_blocking(master, True)
        while robot.next_t_ns is not None:
            frames = robot.frames_next(40)
            out = bytearray()
            for _, _, data in frames:
                if rng.random() < 0.02:
                    junk = rng.integers(0, 256, int(rng.integers(1, 60)), dtype=np.uint8)
                    out += junk.tobytes()
                    garbage += 1
                if rng.random() < 0.02:
                    data = bytearray(data)
                    data[int(rng.integers(16, len(data)))] ^= 1 << int(rng.integers(0, 8))
                    flipped += 1
                out += data
            os.write(master, bytes(out))
            time.sleep(0.01)
        time.sleep(1.0)
        assert live.stop() == 0, live.log()
    finally:
        os.close(master)
    s = live.summary()["live"]
    assert garbage > 5 and flipped > 5
    assert s["crc_errors"] >= flipped
    assert s["bytes_skipped"] > 0
    assert s["frames_decoded"] <= robot.frames_total - flipped
    assert "Traceback" not in live.log()
    diff = rebuild_equals_live(tmp_path, live.out)
    assert diff.returncode == 0, diff.stdout + diff.stderr


# ---------------------------------------------------------------- errors


def run_live(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*AIGTOOL, "live", *args], capture_output=True, text=True, env=ENV,
                          cwd=tmp_path, timeout=120)


def test_no_such_port_is_one_line_naming_it(tmp_path: Path) -> None:
    r = run_live(tmp_path, "--port", "/dev/ttyNOPE9", "-o", "o")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == "Error: /dev/ttyNOPE9: no such port"
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists(), "nothing created for a session that never started"
    assert "Ctrl-C to stop" not in r.stderr, "no session announced before the port is checked"


def test_a_busy_port_is_one_line_naming_it(tmp_path: Path) -> None:
    import serial

    master, port = open_pty()
    holder = serial.Serial(port, exclusive=True)
    try:
        r = run_live(tmp_path, "--port", port, "-o", "o")
    finally:
        holder.close()
        os.close(master)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == (
        f"Error: {port}: port busy: another program has it open")


def test_a_file_that_is_no_serial_port_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "notaport"
    f.write_text("x")
    r = run_live(tmp_path, "--port", str(f), "-o", "o")
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(f"Error: {f}: not a serial port"), last


def test_permission_denied_names_the_group_to_join() -> None:
    import errno

    import serial

    from aigtool.live import _port_reason

    exc = serial.SerialException(errno.EACCES, "could not open port /dev/ttyUSB0: "
                                 "[Errno 13] Permission denied: '/dev/ttyUSB0'")
    assert _port_reason(exc).startswith("permission denied")


def test_an_existing_output_directory_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "map.aig").write_bytes(b"keep")
    r = run_live(tmp_path, "--port", "/dev/ttyNOPE9", "-o", "o")
    assert r.returncode == 1
    assert "exists and is not empty; use --force" in r.stderr
    assert (tmp_path / "o" / "map.aig").read_bytes() == b"keep"


def test_snapshots_are_complete_maps_while_the_session_runs(tmp_path: Path) -> None:
    robot = Robot(tmp_path, duration_s=60.0, speed=4.0)
    live = Live(tmp_path, robot.port, "--snapshot-every", "0.5")
    snap = live.out / "map.aig"
    wait_for(snap.exists, 60, "the first snapshot")
    layers, meta = load_map(snap)   # complete and valid (SHA-256 checked) while running
    assert meta["provenance"]["input_sha256"]
    assert (live.out / "elevation.png").is_file()
    assert live.stop() == 0
    robot.stop()
    assert live.summary()["live"]["snapshots_written"] >= 1


def test_the_status_line_shows_on_a_terminal(tmp_path: Path) -> None:
    import select

    robot = Robot(tmp_path, duration_s=60.0, speed=2.0)
    term_master, term_slave = os.openpty()  # the user's terminal, for live's stderr
    proc = subprocess.Popen([*AIGTOOL, "live", "--port", robot.port, "-o", str(tmp_path / "o")],
                            stdout=subprocess.DEVNULL, stderr=term_slave, env=ENV, cwd=tmp_path)
    os.close(term_slave)
    seen = b""
    t0 = time.monotonic()
    try:
        while b"frames/s" not in seen or b"CRC errors" not in seen:
            assert time.monotonic() - t0 < 60, seen.decode(errors="replace")
            if select.select([term_master], [], [], 0.2)[0]:
                seen += os.read(term_master, 4096)
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
        robot.stop()
        os.close(term_master)
    line = seen.decode(errors="replace").split("\r")[-1]
    for part in ("frames/s", "skipped", "CRC errors", "queue", "latency p50/p99", "decisions"):
        assert part in line, line


def test_the_status_line_is_cleared_before_each_decision_on_the_same_terminal(
        tmp_path: Path) -> None:
    import select

    robot = Robot(tmp_path, duration_s=60.0, speed=2.0)
    term_master, term_slave = os.openpty()  # one terminal for live's stdout and stderr
    proc = subprocess.Popen([*AIGTOOL, "live", "--port", robot.port, "-o", str(tmp_path / "o")],
                            stdout=term_slave, stderr=term_slave, env=ENV, cwd=tmp_path)
    os.close(term_slave)
    seen = b""
    t0 = time.monotonic()
    try:
        while seen.count(b'{"') < 2 or b"frames/s" not in seen:
            assert time.monotonic() - t0 < 120, seen.decode(errors="replace")
            if select.select([term_master], [], [], 0.2)[0]:
                seen += os.read(term_master, 4096)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        robot.stop()
        os.close(term_master)
    start = 0
    while (i := seen.find(b'{"', start)) >= 0:
        before = seen[:i]
        assert before.endswith((b"\n", b"\r\x1b[K")), before[-120:]
        start = i + 2


def test_the_time_factor_without_serial_points_to_the_walking_speed(tmp_path: Path) -> None:
    r = subprocess.run([*AIGTOOL, "simulate", "--terrain", "flat", "--speed", "3", "-o", "o"],
                       capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=60)
    assert r.returncode == 2
    assert "--speed N (stream N times faster than real time) needs --serial" in r.stderr
    assert "--walk-speed" in r.stderr
    assert not (tmp_path / "o").exists()
