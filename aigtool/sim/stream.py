"""The virtual robot: a simulated walk sent frame by frame, answering scan requests.

:class:`VirtualRobot` produces the serial frames of a run (protocol v1) in time order, as the
robot would send them. Without scan requests they are exactly the bytes of the batch run
(:func:`aigtool.sim.simulate.simulate`'s ``serial_bytes``, tested). A scan request (paper
III-C) turns the head to the requested square for :data:`SCAN_DWELL_S` seconds: the laser and
IR sweep it in a Lissajous figure instead of the default scan line, then the head returns to its
scan line. The readings during that time are computed with the same terrain, body and noise
streams as the rest of the run.

:func:`serve_pty` puts the robot behind a pseudo-terminal in real time (or faster), which is what
``aigtool simulate --serial`` runs.
"""

from __future__ import annotations

import math
import os
import select
import signal
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from aigtool.config import Config
from aigtool.errors import AigtoolError
from aigtool.ingest.records import ScanRequest
from aigtool.ingest.serial import (
    FootFrame,
    FrameType,
    ImuFrame,
    JointFrame,
    RangeFrame,
    StreamDecoder,
    encode_frame,
)
from aigtool.robot.head import head_aim
from aigtool.sim.gait import BodyState
from aigtool.sim.sensors import glare_for, head_scan, quantize, range_draws, range_readings
from aigtool.sim.simulate import (
    RANGE_SENSORS,
    START_NS,
    SimSettings,
    check_settings,
    prepare_run,
    sample_ticks,
    sim_seconds,
)

F64 = NDArray[np.float64]

__all__ = ["SCAN_DWELL_S", "ServeStats", "VirtualRobot", "open_pty", "serve_pty"]

SCAN_DWELL_S = 1.0
"""How long the head works on one scan request before it returns to its scan line."""
FOCUS_PERIODS_S = (0.37, 0.23)
"""Periods of the Lissajous sweep over a requested square (x, y): incommensurate, so that the
laser spot covers the square in about a second instead of retracing one line."""

# Frames of one 50 Hz tick, in apply order (JointState, Imu, FootForce: records.kind_order).
_EV_ENCODERS, _EV_IMU, _EV_FEET, _EV_LASER, _EV_IR = range(5)
_EV_TYPES = (FrameType.ENCODERS, FrameType.IMU, FrameType.FEET, FrameType.LASER, FrameType.IR)


def _body_rows(body: BodyState, idx: NDArray[np.int64]) -> BodyState:
    return BodyState(*(getattr(body, f.name)[idx] for f in fields(BodyState)))


@dataclass
class _Focus:
    start_ns: int
    end_ns: int
    center_xy_m: tuple[float, float]
    size_m: float


@dataclass
class _RangeStream:
    name: str
    t_ns: NDArray[np.int64]
    body: BodyState
    pan: F64          # quantised default scan
    tilt: F64
    range_m: F64      # readings along the default scan
    draws: Any        # RangeDraws of every reading of the run
    sensor: Any       # RangeSensorConfig
    fov: float


class VirtualRobot:
    """A simulated run, sent as serial frames in time order, that honours scan requests.

    Parameters
    ----------
    settings : SimSettings
        The run (terrain, duration, seed, gait, ...), as for ``simulate``.
    cfg : Config
        Robot geometry and sensor models.
    dwell_s : float
        How long the head stays on a requested square.
    """

    def __init__(self, settings: SimSettings, cfg: Config, *,
                 dwell_s: float = SCAN_DWELL_S) -> None:
        check_settings(settings, cfg)
        self.settings = settings
        self.cfg = cfg
        self.dwell_ns = int(round(dwell_s * 1e9))
        run = prepare_run(settings, cfg)
        self.plan = run.plan
        self._run = run
        res = cfg.sim.encoder_resolution_rad
        self._res = res
        self._ranges: list[_RangeStream] = []
        self._glare = glare_for(settings.terrain, cfg.sim)
        for name, period, offset, section, fov in RANGE_SENSORS:
            sensor = getattr(cfg.sensors, section)
            t_r = sample_ticks(settings.duration_s, period, offset)
            tau = sim_seconds(t_r)
            # measured sim.range_latency_s before the stamp (as aigtool.sim.simulate)
            tau_m = tau - cfg.sim.range_latency_s
            body = self.plan.body_state(tau_m)
            pan_m, tilt_m = head_scan(tau_m, self.plan, cfg.sim)
            draws = range_draws(t_r.shape[0], sensor, run.rngs[name])
            readings = range_readings(self.plan, body, pan_m, tilt_m, name, sensor,
                                      settings.outlier_fraction, draws, self._glare)
            pan, tilt = head_scan(tau, self.plan, cfg.sim)
            self._ranges.append(_RangeStream(name, t_r, body, quantize(pan, res),
                                             quantize(tilt, res), readings.range_m, draws,
                                             sensor, fov))
        # The schedule: every frame of the run as (t_ns, event kind, index), in send order.
        parts_t = [np.repeat(run.t_j, 3)]
        parts_k = [np.tile(np.array([_EV_ENCODERS, _EV_IMU, _EV_FEET]), run.t_j.shape[0])]
        parts_i = [np.repeat(np.arange(run.t_j.shape[0]), 3)]
        for kind, rs in zip((_EV_LASER, _EV_IR), self._ranges, strict=True):
            parts_t.append(rs.t_ns)
            parts_k.append(np.full(rs.t_ns.shape[0], kind))
            parts_i.append(np.arange(rs.t_ns.shape[0]))
        t_all = np.concatenate(parts_t)
        k_all = np.concatenate(parts_k)
        i_all = np.concatenate(parts_i)
        order = np.lexsort((k_all, t_all))
        self._ev_t = t_all[order]
        self._ev_kind = k_all[order]
        self._ev_index = i_all[order]
        self._next = 0
        self._focus: _Focus | None = None
        self.requests_received = 0
        self.readings_on_request = 0
        self.unreachable_on_request = 0

    # ------------------------------------------------------------ public

    @property
    def frames_total(self) -> int:
        """Return how many frames the whole run sends."""
        return int(self._ev_t.shape[0])

    @property
    def frames_sent(self) -> int:
        """Return how many frames :meth:`frames_until` has produced so far."""
        return self._next

    @property
    def next_t_ns(self) -> int | None:
        """Return the robot time of the next frame, or None at the end of the run."""
        return int(self._ev_t[self._next]) if self._next < self._ev_t.shape[0] else None

    @property
    def end_t_ns(self) -> int:
        """Return the robot time of the last frame (the start time for an empty run)."""
        return int(self._ev_t[-1]) if self._ev_t.shape[0] else START_NS

    def request(self, req: ScanRequest) -> None:
        """Point the head at the square of `req` from the next frame on, for the dwell time.

        A newer request replaces the one being worked on (the newest decision counts).
        """
        start = self.next_t_ns if self.next_t_ns is not None else self.end_t_ns
        cx, cy = (float(v) for v in np.asarray(req.center_xy_m, dtype=np.float64))
        self._focus = _Focus(start, start + self.dwell_ns, (cx, cy), float(req.size_m))
        self.requests_received += 1

    def frames_until(self, t_end_ns: int) -> list[tuple[int, int, bytes]]:
        """Return the frames with robot time <= `t_end_ns` not sent yet: (t_ns, type, bytes)."""
        stop = int(np.searchsorted(self._ev_t, t_end_ns, side="right"))
        return self._frames(stop)

    def frames_next(self, n: int) -> list[tuple[int, int, bytes]]:
        """Return the next `n` frames (fewer at the end of the run)."""
        return self._frames(min(self._next + n, int(self._ev_t.shape[0])))

    # ------------------------------------------------------------ frames

    def _frames(self, stop: int) -> list[tuple[int, int, bytes]]:
        lo = self._next
        if stop <= lo:
            return []
        self._next = stop
        ev_t = self._ev_t[lo:stop]
        ev_k = self._ev_kind[lo:stop]
        ev_i = self._ev_index[lo:stop]
        head_j = self._focused_heads(ev_t, ev_k, ev_i)
        ranges = [self._focused_ranges(ev_t, ev_k, ev_i, kind, rs)
                  for kind, rs in zip((_EV_LASER, _EV_IR), self._ranges, strict=True)]
        run = self._run
        out: list[tuple[int, int, bytes]] = []
        for t, kind, i in zip(ev_t.tolist(), ev_k.tolist(), ev_i.tolist(), strict=True):
            if kind == _EV_ENCODERS:
                q = run.q20[i]
                if i in head_j:
                    q = q.copy()
                    q[18:20] = head_j[i]
                frame: Any = JointFrame(t, q)
            elif kind == _EV_IMU:
                frame = ImuFrame(t, run.gyro[i], run.acc[i])
            elif kind == _EV_FEET:
                frame = FootFrame(t, run.forces[i])
            else:
                rs = self._ranges[kind - _EV_LASER]
                pan, tilt, rng = ranges[kind - _EV_LASER].get(
                    i, (rs.pan[i], rs.tilt[i], rs.range_m[i]))
                frame = RangeFrame(t, rs.name, float(pan), float(tilt), float(rng),
                                   rs.sensor.min_range_m, rs.sensor.max_range_m, rs.fov)
            out.append((t, int(_EV_TYPES[kind]), encode_frame(frame)))
        return out

    def _focus_mask(self, t: NDArray[np.int64]) -> NDArray[np.bool_]:
        f = self._focus
        if f is None:
            return np.zeros(t.shape[0], dtype=np.bool_)
        return (t >= f.start_ns) & (t < f.end_ns)

    def _aim(self, t_ns: NDArray[np.int64], body: BodyState
             ) -> tuple[F64, F64, NDArray[np.bool_]]:
        """Return quantised pan, tilt and feasibility of the focus sweep at times `t_ns`."""
        f = self._focus
        assert f is not None
        tau = (t_ns - f.start_ns).astype(np.float64) * 1e-9
        half = 0.5 * f.size_m
        target_w = np.empty((t_ns.shape[0], 3))
        target_w[:, 0] = f.center_xy_m[0] + half * np.sin(2 * math.pi * tau / FOCUS_PERIODS_S[0])
        target_w[:, 1] = f.center_xy_m[1] + half * np.sin(2 * math.pi * tau / FOCUS_PERIODS_S[1])
        # The robot aims at its nominal ground (body height below base_link), as on its scan
        # line; the beam then meets the real terrain wherever it is.
        target_w[:, 2] = body.position_m[:, 2] - self.plan.model.body_height_m
        target_b = np.einsum("nji,nj->ni", body.rotation, target_w - body.position_m)
        pan, tilt, ok = head_aim(target_b, self.plan.model.head)
        return quantize(pan, self._res), quantize(tilt, self._res), ok

    def _focused_heads(self, ev_t: NDArray[np.int64], ev_k: NDArray[np.int64],
                       ev_i: NDArray[np.int64]) -> dict[int, F64]:
        sel = (ev_k == _EV_ENCODERS) & self._focus_mask(ev_t)
        if not sel.any():
            return {}
        idx = ev_i[sel]
        body = _body_rows(self._run.body_j, idx)
        pan, tilt, ok = self._aim(ev_t[sel], body)
        return {int(i): np.array([p, q]) for i, p, q, good
                in zip(idx.tolist(), pan.tolist(), tilt.tolist(), ok.tolist(), strict=True)
                if good}

    def _focused_ranges(self, ev_t: NDArray[np.int64], ev_k: NDArray[np.int64],
                        ev_i: NDArray[np.int64], kind: int, rs: _RangeStream
                        ) -> dict[int, tuple[float, float, float]]:
        sel = (ev_k == kind) & self._focus_mask(ev_t)
        if not sel.any():
            return {}
        idx = ev_i[sel]
        body = _body_rows(rs.body, idx)
        pan, tilt, ok = self._aim(ev_t[sel], body)
        self.unreachable_on_request += int((~ok).sum())
        if not ok.any():
            return {}
        idx, pan, tilt = idx[ok], pan[ok], tilt[ok]
        draws = rs.draws[idx]
        readings = range_readings(self.plan, _body_rows(rs.body, idx), pan, tilt, rs.name,
                                  rs.sensor, self.settings.outlier_fraction, draws,
                                  self._glare)
        self.readings_on_request += int(idx.shape[0])
        return {int(i): (p, q, r) for i, p, q, r in zip(
            idx.tolist(), pan.tolist(), tilt.tolist(), readings.range_m.tolist(), strict=True)}


# ---------------------------------------------------------------- the pseudo-terminal


def open_pty(link: Path | None = None) -> tuple[int, str]:
    """Open a pseudo-terminal in raw mode; return the master's fd and the device path.

    With `link`, a symbolic link to the device is made there (replacing an earlier link), the
    way udev names a serial adapter (``/dev/serial/by-id/...``): a reader that knows the link
    finds the robot again after a restart.
    """
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    # The robot does not hold the device open itself: the master then sees a hang-up while no
    # reader has it open, which is how it knows when a reader is attached.
    os.close(slave)
    os.set_blocking(master, False)
    if link is not None:
        tmp = link.with_name(link.name + ".tmp")
        try:
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(path)
            tmp.replace(link)
        except OSError as exc:
            os.close(master)
            raise AigtoolError(f"{link}: cannot make the link to {path}: "
                               f"{exc.strerror or exc}") from None
    return master, path


@dataclass
class ServeStats:
    """What a served run did."""

    frames_written: int = 0
    frames_dropped: int = 0     # nobody reading, or the reader fell so far behind the line filled
    bytes_written: int = 0
    requests: int = 0
    request_bytes: int = 0
    request_skipped_bytes: int = 0
    wall_s: float = 0.0
    finished: bool = False      # the whole walk was sent


def _reader_attached(poller: select.poll) -> bool:
    return not any(ev & select.POLLHUP for _, ev in poller.poll(0))


def serve_pty(robot: VirtualRobot, master: int, *, speed: float = 1.0,
              timing: IO[str] | None = None, hold: bool = True,
              on_event: Callable[[str], None] | None = None,
              wait_for_reader_s: float | None = None, lossless: bool = False) -> ServeStats:
    """Stream `robot`'s frames over the pty `master` at `speed` times real time.

    Waits until a reader opens the device, then sends each frame when its robot time comes
    (robot time runs `speed` times faster than the wall clock). Scan requests read back from the
    line go to :meth:`VirtualRobot.request`. A frame that cannot be written at once (nobody
    reading, or a full line) is dropped and counted, as a UART would lose it; with `lossless` the
    robot waits for the line instead (a flow-controlled line: robot time then lags when the
    reader falls behind, and no frame is ever cut). After the walk the device stays open,
    silent, until SIGINT or SIGTERM when `hold`; otherwise it returns.

    `timing`, if given, receives a CSV line ``t_ns,type,mono_ns`` per frame written
    (``time.monotonic_ns()`` right after the write), for the latency benchmark.
    """
    if not (math.isfinite(speed) and speed > 0):
        raise AigtoolError(f"simulate: --speed = {speed!r} is invalid: expected a factor > 0")
    say = on_event or (lambda _msg: None)
    st = ServeStats()
    stop = {"flag": False}

    def _stop(signum: int, _frame: Any) -> None:
        stop["flag"] = True

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    poller = select.poll()
    poller.register(master, select.POLLIN)
    decoder = StreamDecoder("scan requests")
    if timing is not None:
        timing.write("t_ns,type,mono_ns\n")
    try:
        if not _wait_for_reader(poller, stop, wait_for_reader_s):
            return st
        # Let the reader finish opening (it flushes its input when it configures the port).
        time.sleep(0.2)
        say("reader attached; walking")
        wall0 = time.monotonic()
        robot_t0 = robot.next_t_ns if robot.next_t_ns is not None else START_NS
        while not stop["flag"]:
            _read_requests(master, decoder, robot, st)
            nxt = robot.next_t_ns
            if nxt is None:
                break
            due = (nxt - robot_t0) * 1e-9 / speed - (time.monotonic() - wall0)
            if due > 0:
                time.sleep(min(due, 0.05))
                continue
            now_robot = robot_t0 + int((time.monotonic() - wall0) * speed * 1e9)
            for t_ns, ftype, data in robot.frames_until(now_robot):
                if lossless:
                    n = _write_all(master, data, poller, decoder, robot, st, stop)
                else:
                    try:
                        n = os.write(master, data)
                    except (BlockingIOError, OSError):
                        n = 0
                _count_write(st, n, len(data), t_ns, ftype, timing)
        st.finished = robot.next_t_ns is None
        st.wall_s = time.monotonic() - wall0
        if st.finished and not hold:
            # Closing the master discards what the reader has not read yet: give it time.
            time.sleep(0.5)
        if st.finished:
            say(f"walk finished: {st.frames_written} frames sent, {st.frames_dropped} dropped, "
                f"{st.requests} scan requests received"
                + ("; the port stays open until Ctrl-C" if hold else ""))
        while hold and not stop["flag"]:
            _read_requests(master, decoder, robot, st)
            time.sleep(0.1)
        return st
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if timing is not None:
            timing.flush()


def _wait_for_reader(poller: select.poll, stop: dict[str, bool],
                     wait_for_reader_s: float | None) -> bool:
    """Return True once a reader has opened the device, False on a stop first."""
    t_wait = time.monotonic()
    while not _reader_attached(poller):
        if stop["flag"]:
            return False
        if wait_for_reader_s is not None and time.monotonic() - t_wait > wait_for_reader_s:
            raise AigtoolError(f"simulate: no reader opened the port within "
                               f"{wait_for_reader_s:g} s")
        time.sleep(0.01)
    return True


def _count_write(st: ServeStats, n: int, size: int, t_ns: int, ftype: int,
                 timing: IO[str] | None) -> None:
    """Count one frame's write of `n` of its `size` bytes (a short write drops the frame)."""
    if n == size:
        st.frames_written += 1
        st.bytes_written += n
        if timing is not None:
            timing.write(f"{t_ns},{ftype},{time.monotonic_ns()}\n")
    else:
        # A partial write leaves a cut frame on the line, as a UART overrun would: the reader
        # resynchronises on the next one.
        st.frames_dropped += 1
        st.bytes_written += max(n, 0)


def _write_all(master: int, data: bytes, poller: select.poll, decoder: StreamDecoder,
               robot: VirtualRobot, st: ServeStats, stop: dict[str, bool]) -> int:
    """Return the bytes of `data` written, waiting while the line is full (until a stop)."""
    done = 0
    while done < len(data):
        try:
            done += os.write(master, data[done:])
            continue
        except BlockingIOError:
            pass
        except OSError:
            return done
        if stop["flag"] or not _reader_attached(poller):
            return done
        # Keep reading the scan requests while waiting: a reader blocked on writing them
        # would otherwise never drain the line.
        _read_requests(master, decoder, robot, st)
        time.sleep(0.002)
    return done


def _read_requests(master: int, decoder: StreamDecoder, robot: VirtualRobot,
                   st: ServeStats) -> None:
    while True:
        try:
            data = os.read(master, 4096)
        except (BlockingIOError, OSError):
            return
        if not data:
            return
        st.request_bytes += len(data)
        for rec in decoder.feed(data):
            if isinstance(rec, ScanRequest):
                robot.request(rec)
                st.requests += 1
        st.request_skipped_bytes = decoder.stats.bytes_skipped
