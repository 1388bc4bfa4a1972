"""`aigtool live`: the build pipeline on a serial line, as the frames arrive.

One loop in one thread: it waits for bytes on the port (select), appends them to the capture
file, decodes them (protocol v1), puts the records in apply order
(:class:`aigtool.ingest.order.RecordOrder` with the serial stream's rule, as ``build`` does for a
capture) and feeds the :class:`aigtool.pipeline.Pipeline` with whatever has arrived, so the
batches grow by themselves when the machine falls behind (the bytes wait in the kernel's
buffer meanwhile). At every lift-off the footholds stage decides with the map as it stands;
the decision goes to stdout as one JSON line and, when cred(L) <= cred_min, a scan request
goes back to the robot (paper III-C).

Map snapshots are written by a forked child process, so that writing them does not hold up the
next decision; the final map is written the way ``build`` writes it, from the same pipeline
state that ``build`` reaches on the capture: ``aigtool build capture.serial`` gives the same
``map.aig``, byte for byte.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from aigtool.config import Config
from aigtool.errors import AigtoolError, OutputError
from aigtool.footholds import DecisionRecorder
from aigtool.grid.fuzzy import RuleSet
from aigtool.ingest.order import RecordOrder
from aigtool.ingest.records import FootForce, LogDefects, Record
from aigtool.ingest.serial import (
    FrameType,
    ScanRequestFrame,
    StreamDecoder,
    encode_frame,
    frame_type_of,
)
from aigtool.pipeline import LiftOff, Pipeline, choose_pose_source

__all__ = ["LiveOptions", "LiveResult", "PortError", "open_port", "run_live", "warm_up"]

SERIAL_REORDER_WINDOW_NS = 0
"""The serial stream's order rule (docs/serial-protocol.md, "Order"); ``build`` uses the same."""
FLUSH_EVERY_S = 0.5
"""The capture is flushed (and synced to disk) at least this often."""
SILENCE_S = 2.0
"""A line without a byte for this long is reported as silent."""
STATUS_EVERY_S = 0.5
READ_BYTES = 65536


class PortError(AigtoolError):
    """The serial port cannot be opened or was lost."""


@dataclass
class LiveOptions:
    """What `aigtool live` was asked to do."""

    port: str
    out_dir: Path
    baud: int = 460_800
    record: Path | None = None          # default: out_dir / "capture.serial"
    snapshot_every_s: float = 10.0      # 0: only the final map
    reconnect_s: float = 10.0
    force: bool = False
    timing: Path | None = None          # per-frame latency log, for the benchmark

    @property
    def capture_path(self) -> Path:
        return self.record if self.record is not None else self.out_dir / "capture.serial"


@dataclass
class LiveResult:
    """How a session ended and what it saw."""

    summary: dict[str, Any]
    lost_port: str | None = None        # why the session ended on a lost port, else None


def open_port(name: str, baud: int) -> Any:
    """Return the opened port (pyserial), or raise :class:`PortError` naming it."""
    import serial

    try:
        return serial.Serial(name, baud, timeout=0, write_timeout=0.5, exclusive=True)
    except serial.SerialException as exc:
        raise PortError(f"{name}: {_port_reason(exc)}") from None
    except (OSError, ValueError) as exc:
        raise PortError(f"{name}: cannot open the port: {exc}") from None


def _port_reason(exc: Exception) -> str:
    import errno

    code = getattr(exc, "errno", None)
    text = str(exc)
    if code == errno.ENOENT or "No such file" in text:
        return "no such port"
    if code == errno.EACCES or "Permission denied" in text:
        return ("permission denied (add yourself to the group that owns the device, e.g. "
                "dialout, and log in again)")
    if code in (errno.EBUSY, errno.EAGAIN) or "exclusively lock" in text:
        return "port busy: another program has it open"
    if "Could not configure port" in text or code == errno.ENOTTY:
        return f"not a serial port ({text})"
    return f"cannot open the port: {text}"


# ---------------------------------------------------------------- the port


class _Port:
    """The serial port: bytes off it and into the capture file; reopened by name when it
    vanishes; scan requests written to it."""

    def __init__(self, opts: LiveOptions, port: Any, capture: IO[bytes] | None,
                 say: Callable[[str], None], stop: threading.Event) -> None:
        self.opts = opts
        self.port = port
        self.capture = capture
        self.say = say
        self.stop = stop                    # set by SIGINT/SIGTERM: also ends a reconnection
        self.lost: str | None = None        # set when the port is gone for good
        self.reconnects = 0
        self.last_byte_mono = time.monotonic()
        self._last_flush = time.monotonic()

    def read(self, timeout_s: float) -> bytes | None:
        """Wait up to `timeout_s` for bytes and return what is there (recorded in the capture);
        b"" if nothing came or the port came back after vanishing, None once it is gone for
        good (``lost`` says why)."""
        import select

        import serial

        try:
            ready, _, _ = select.select([self.port.fileno()], [], [], timeout_s)
            data = self.port.read(READ_BYTES) if ready else b""
        except (serial.SerialException, OSError, ValueError, TypeError) as exc:
            return b"" if self._reconnect(exc) else None
        now = time.monotonic()
        if data:
            self.last_byte_mono = now
            if self.capture is not None:
                self.capture.write(data)
        if self.capture is not None and now - self._last_flush >= FLUSH_EVERY_S:
            self._flush()
        return data

    def waiting(self) -> int:
        """Return how many received bytes wait in the driver's buffer (0 if unknown)."""
        try:
            return int(self.port.in_waiting)
        except Exception:  # a vanished port: the next read reports it
            return 0

    def _flush(self) -> None:
        self._last_flush = time.monotonic()
        if self.capture is None:
            return
        self.capture.flush()
        with contextlib.suppress(OSError):
            os.fsync(self.capture.fileno())

    def _reconnect(self, exc: Exception) -> bool:
        port = self.opts.port
        self._flush()
        with contextlib.suppress(Exception):
            self.port.close()
        budget = self.opts.reconnect_s
        self.say(f"{port}: port lost ({exc}); retrying for {budget:g} s")
        t0 = time.monotonic()
        while not self.stop.is_set():
            try:
                new = open_port(port, self.opts.baud)
            except PortError as err:
                if time.monotonic() - t0 >= budget:
                    self.lost = (f"{port}: port lost and not back within {budget:g} s "
                                 f"({str(err).removeprefix(port + ': ')})")
                    return False
                self.stop.wait(0.2)
                continue
            self.port = new
            self.reconnects += 1
            self.say(f"{port}: reconnected after {time.monotonic() - t0:.1f} s")
            return True
        return False

    def send(self, data: bytes) -> bool:
        """Write `data` to the robot; False if the port is not there to take it."""
        try:
            self.port.write(data)
            return True
        except Exception:  # the next read notices a lost port and reconnects
            return False


# ---------------------------------------------------------------- snapshots


class _Snapshots:
    """Writes map snapshots from a forked child process, so the session does not wait for them.

    ``fork`` gives the child a copy-on-write image of the map as it stands, at the cost of
    copying the page tables (a few milliseconds) instead of copying and packing the ~100 MB
    base map in the session's thread; the child packs, compresses and draws, renames the files
    into place and exits. A snapshot due while the previous one is still being written is
    skipped (counted).
    """

    def __init__(self, out_dir: Path, cfg: Config) -> None:
        self.out_dir = out_dir
        self.cfg = cfg
        self.written = 0
        self.skipped = 0
        self.failed = 0
        self._pid: int | None = None

    @property
    def busy(self) -> bool:
        if self._pid is None:
            return False
        pid, status = os.waitpid(self._pid, os.WNOHANG)
        if pid == 0:
            return True
        self._reap(status)
        return False

    def _reap(self, status: int) -> None:
        if os.waitstatus_to_exitcode(status) == 0:
            self.written += 1
        else:
            self.failed += 1
        self._pid = None

    def start(self, pipe: Pipeline, prov: dict[str, str]) -> None:
        if self.busy:
            self.skipped += 1
            return
        if not hasattr(os, "fork"):
            self._write(pipe, prov)
            self.written += 1
            return
        pid = os.fork()
        if pid == 0:  # the child: write, and leave without running any of the parent's exits
            code = 1
            try:
                self._write(pipe, prov)
                code = 0
            except BaseException:
                pass
            finally:
                os._exit(code)
        self._pid = pid

    def _write(self, pipe: Pipeline, prov: dict[str, str]) -> None:
        from aigtool.build import draw_pictures, map_layers, picture_jobs
        from aigtool.grid.globalmap import combined_raster
        from aigtool.report.files import save_map

        tmp = self.out_dir / f".snapshot-{os.getpid()}.tmp"
        tmp.mkdir(exist_ok=True)
        layers, meta = map_layers(pipe, prov)
        save_map(tmp / "map.aig", layers, meta, force=True)
        raster = combined_raster(pipe.global_map, pipe.base_map)
        _, traj = pipe.trajectory
        for name, data in draw_pictures(picture_jobs(raster, traj, self.cfg,
                                                     f"{pipe.records_seen} records (live)")):
            (tmp / name).write_bytes(data)
        for name in ("map.aig", "elevation.png", "credibility.png"):
            os.replace(tmp / name, self.out_dir / name)
        tmp.rmdir()

    def wait(self) -> None:
        if self._pid is not None:
            _, status = os.waitpid(self._pid, 0)
            self._reap(status)


# ---------------------------------------------------------------- the session


@dataclass
class _Stats:
    frames_prev: int = 0
    t_prev: float = field(default_factory=time.monotonic)
    latencies_ms: deque[float] = field(default_factory=lambda: deque(maxlen=20_000))
    decision_ms: list[float] = field(default_factory=list)
    scan_requests_sent: int = 0
    scan_requests_failed: int = 0
    silent_periods: int = 0


def warm_up(rules: RuleSet) -> None:
    """Run the pipeline and the footholds stage once on a few simulated seconds.

    The compiled kernels are compiled (or loaded from their cache) on first use, which takes
    about a second: done here, before the port opens, instead of while the first frames wait.
    The kernels do not depend on the configuration, so the default robot walks here.
    """
    from aigtool.ingest.serial import decode_bytes
    from aigtool.sim.simulate import settings_from_config, simulate

    cfg = Config()
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=4.0), cfg)
    records, _ = decode_bytes(sim.serial_bytes)
    recorder = DecisionRecorder(cfg.footholds)
    pipe = Pipeline(cfg, rules, pose_source="legs", on_liftoff=recorder)
    for start in range(0, len(records), 7):
        pipe.feed(records[start:start + 7])


def run_live(opts: LiveOptions, cfg: Config, rules: RuleSet, *,
             emit: Callable[[str], None], say: Callable[[str], None],
             status: Callable[[str], None] | None = None,
             t_start: float | None = None) -> LiveResult:
    """Run a live session until SIGINT/SIGTERM or a lost port; write the final outputs.

    Parameters
    ----------
    opts : LiveOptions
    cfg, rules
        Configuration and fuzzy rules, as for ``build``.
    emit : callable
        Receives each decision as a one-line JSON string (stdout).
    say : callable
        Receives one-line messages (port lost, silent line, snapshots failing).
    status : callable, optional
        Receives the status line every half second (only when stderr is a terminal).

    Raises
    ------
    PortError
        The port cannot be opened.
    OutputError
        The output directory or the capture exists (without ``force``) or cannot be written.
    """
    from aigtool.build import remember_latest, write_build
    from aigtool.report.decisions import decision_json_line, decision_rows
    from aigtool.report.provenance import provenance_of_digest

    t0 = time.perf_counter() if t_start is None else t_start
    out_dir = opts.out_dir
    capture_path = opts.capture_path
    _check_outputs(out_dir, capture_path, opts.force)
    # Fail fast on a wrong port, before anything is created or compiled; then warm up with
    # the port closed (a UART's few kilobytes of buffer would overflow meanwhile) and open it
    # for good.
    open_port(opts.port, opts.baud).close()
    _prepare_outputs(out_dir, capture_path, opts.force)
    warm_up(rules)
    port = open_port(opts.port, opts.baud)
    try:
        capture = capture_path.open("wb")
    except OSError as exc:
        port.close()
        raise OutputError(f"{capture_path}: cannot write: {exc.strerror or exc}") from None
    timing = None
    if opts.timing is not None:
        try:
            timing = opts.timing.open("w")
        except OSError as exc:
            port.close()
            capture.close()
            raise OutputError(f"{opts.timing}: cannot write: {exc.strerror or exc}") from None
        timing.write("kind,t_ns,type,recv_mono_ns,picked_mono_ns,start_mono_ns,done_mono_ns\n")

    recorder = DecisionRecorder(cfg.footholds)
    stats = _Stats()
    # t_ns of a foot frame being applied -> (received, decoded, feed start)
    feet_arrival: dict[int, tuple[int, int, int]] = {}
    decoder = StreamDecoder(opts.port)
    newest_t = 0  # the robot time of the newest frame decoded: a scan request's stamp
    stop = threading.Event()
    line = _Port(opts, port, capture, say, stop)

    def on_liftoff(pipe: Pipeline, event: LiftOff) -> None:
        recorder(pipe, event)
        d = recorder.decisions[-1]
        row = decision_rows([d])[0]
        emit(decision_json_line(row))
        done = time.monotonic_ns()
        stamps = feet_arrival.get(event.t_ns)
        if stamps is not None:
            stats.decision_ms.append((done - stamps[0]) * 1e-6)
            if timing is not None:
                timing.write(f"decision,{event.t_ns},{int(FrameType.FEET)},{stamps[0]},"
                             f"{stamps[1]},{stamps[2]},{done}\n")
        if d.scan_request:
            frame = encode_frame(ScanRequestFrame(newest_t, d.nominal_m[:2],
                                                  cfg.footholds.map_size_m))
            if line.send(frame):
                stats.scan_requests_sent += 1
            else:
                stats.scan_requests_failed += 1

    pipe = Pipeline(cfg, rules, pose_source=choose_pose_source(cfg.pose.source, False, False),
                    on_liftoff=on_liftoff)
    order = RecordOrder(SERIAL_REORDER_WINDOW_NS)
    sha = hashlib.sha256()
    snapshots = _Snapshots(out_dir, cfg)

    def _on_signal(signum: int, _frame: Any) -> None:
        stop.set()
        # A second Ctrl-C stops at once (outputs stay as they were: complete or absent).
        signal.signal(signal.SIGINT, signal.default_int_handler)

    old_handlers = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def take(data: bytes, recv_ns: int) -> None:
        """Decode `data` (received at `recv_ns`) and put its records in order."""
        nonlocal newest_t
        picked = time.monotonic_ns()
        sha.update(data)
        for rec in decoder.feed(data):
            order.push(rec, (recv_ns, picked))
            newest_t = max(newest_t, rec.t_ns)

    def apply(items: list[tuple[Record, Any]], at_end: bool = False) -> None:
        if not items:
            return
        recs = [r for r, _ in items]
        start = time.monotonic_ns()
        for r, (recv, picked) in items:
            if isinstance(r, FootForce):
                feet_arrival[r.t_ns] = (recv, picked, start)
        pipe.feed(recs)
        done = time.monotonic_ns()
        # The newest records wait for a later one (the order rule); at the end of the session
        # they are applied when it stops, which says nothing about the latency.
        kind = "frame_at_end" if at_end else "frame"
        for r, (recv, picked) in items:
            ft = frame_type_of(r)
            if ft is None:
                continue
            if not at_end:
                stats.latencies_ms.append((done - recv) * 1e-6)
            if timing is not None:
                timing.write(f"{kind},{r.t_ns},{ft},{recv},{picked},{start},{done}\n")
        feet_arrival.clear()

    # Everything alive now (modules, the warmed-up kernels, the configuration) is moved out of
    # the cyclic collector's sight, so that its full collections stay short during the session.
    gc.collect()
    gc.freeze()
    last_status = last_snapshot = time.monotonic()
    silent = False
    try:
        while not stop.is_set():
            data = line.read(0.05)
            if data is None:
                break
            if data:
                take(data, time.monotonic_ns())
                apply(order.ready())
            now = time.monotonic()
            gap = now - line.last_byte_mono
            if gap >= SILENCE_S and not silent:
                silent = True
                stats.silent_periods += 1
                say(f"{opts.port}: no data for {gap:.0f} s (is the robot sending?)")
            elif silent and gap < SILENCE_S:
                silent = False
                say(f"{opts.port}: data again")
            if opts.snapshot_every_s > 0 and now - last_snapshot >= opts.snapshot_every_s:
                last_snapshot = now
                failed = snapshots.failed
                if pipe.base_map is not None:
                    snapshots.start(pipe, provenance_of_digest(sha.hexdigest(), cfg, rules))
                if snapshots.failed > failed:
                    say(f"{out_dir}: a map snapshot could not be written")
            if status is not None and now - last_status >= STATUS_EVERY_S:
                status(_status_line(decoder, stats, line.waiting(), now - last_status,
                                    len(recorder.decisions)))
                last_status = now
    finally:
        line._flush()
        signal.signal(signal.SIGINT, old_handlers[signal.SIGINT])
        signal.signal(signal.SIGTERM, old_handlers[signal.SIGTERM])
        with contextlib.suppress(Exception):
            line.port.close()
        capture.close()
        snapshots.wait()
    for rec in decoder.close():
        now_ns = time.monotonic_ns()
        order.push(rec, (now_ns, now_ns))
    apply(order.ready(), at_end=True)
    apply(order.drain(), at_end=True)
    if timing is not None:
        timing.close()

    dstats = decoder.stats
    defects = LogDefects(bytes_skipped=dstats.bytes_skipped, crc_errors=dstats.crc_errors,
                         frames_decoded=dstats.frames_decoded)
    lat = np.asarray(stats.latencies_ms)
    dec = np.asarray(stats.decision_ms)
    live_summary = {"live": {
        "port": opts.port, "capture": str(capture_path), "bytes_received": dstats.bytes_total,
        "frames_decoded": dstats.frames_decoded, "bytes_skipped": dstats.bytes_skipped,
        "crc_errors": dstats.crc_errors, "length_errors": dstats.length_errors,
        "unknown_frames": dstats.unknown_frames, "truncated_frames": dstats.truncated_frames,
        "reconnects": line.reconnects, "silent_periods": stats.silent_periods,
        "scan_requests_sent": stats.scan_requests_sent,
        "scan_requests_failed": stats.scan_requests_failed,
        "snapshots_written": snapshots.written, "snapshots_skipped": snapshots.skipped,
        "snapshots_failed": snapshots.failed,
        "latency_ms": _percentiles(lat), "decision_latency_ms": _percentiles(dec),
        "ended": "port lost" if line.lost else "stopped"}}
    prov = provenance_of_digest(sha.hexdigest(), cfg, rules)
    final_tmp = out_dir / ".final"
    summary = write_build(final_tmp, pipe, recorder, log_path=capture_path,
                          log_format="serial", defects=defects, late=order.late, prov=prov,
                          force=True, t0=t0, extra=live_summary)
    for member in sorted(final_tmp.iterdir()):
        os.replace(member, out_dir / member.name)
    final_tmp.rmdir()
    remember_latest(out_dir)
    return LiveResult(summary, line.lost)


def _check_outputs(out_dir: Path, capture: Path, force: bool) -> None:
    from aigtool.report.files import check_replaceable

    # live writes its files into out_dir (it never removes the directory itself): refuse a
    # directory that holds an input, and a capture path that is one.
    check_replaceable(out_dir, directory=True, working_dir=False)
    check_replaceable(capture, directory=False)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a directory")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise OutputError(f"{out_dir} exists and is not empty; use --force to overwrite")
    if capture.exists() and not force:
        raise OutputError(f"{capture} exists; use --force to overwrite")


def _prepare_outputs(out_dir: Path, capture: Path, force: bool) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        capture.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create: {exc.strerror or exc}") from None
    if force:
        import shutil

        for p in [out_dir / "summary.json", out_dir / ".final",
                  *out_dir.glob(".snapshot-*.tmp")]:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)


def _percentiles(values: np.ndarray) -> dict[str, float | int | None]:
    if values.size == 0:
        return {"count": 0, "p50": None, "p99": None, "max": None}
    return {"count": int(values.size), "p50": round(float(np.percentile(values, 50)), 3),
            "p99": round(float(np.percentile(values, 99)), 3),
            "max": round(float(values.max()), 3)}


def _status_line(decoder: StreamDecoder, stats: _Stats, depth: int, dt: float,
                 decisions: int) -> str:
    s = decoder.stats
    rate = (s.frames_decoded - stats.frames_prev) / dt if dt > 0 else 0.0
    stats.frames_prev = s.frames_decoded
    recent = list(stats.latencies_ms)[-500:]
    lat = f"{np.percentile(recent, 50):.1f}/{np.percentile(recent, 99):.1f} ms" if recent else "-"
    return (f"{rate:7.0f} frames/s  {s.frames_decoded} frames  skipped {s.bytes_skipped} B  "
            f"CRC errors {s.crc_errors}  queue {depth} B  latency p50/p99 {lat}  "
            f"decisions {decisions}  scan requests {stats.scan_requests_sent}")
