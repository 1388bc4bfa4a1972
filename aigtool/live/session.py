"""A live session: the pipeline and the footholds stage on a serial line, frame by frame.

:class:`LiveSession` holds everything one session keeps (the port, the decoder, the record
order, the pipeline, the decisions, the latency statistics) and runs as open / step / finish;
:meth:`LiveSession.run` drives it until SIGINT/SIGTERM or a lost port (:func:`run_live` in
one call).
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

from aigtool.build import grid_kernels_cold, remember_latest, write_build
from aigtool.config import Config
from aigtool.errors import IngestError, OutputError
from aigtool.fastpath import after_last_liftoff
from aigtool.footholds import DecisionRecorder
from aigtool.grid.fuzzy import RuleSet
from aigtool.ingest.order import CLOCK_RESTART_NS, OrderCounts, RecordOrder
from aigtool.ingest.records import FootForce, JointState, LogDefects, Record
from aigtool.ingest.serial import (
    FrameType,
    ScanRequestFrame,
    StreamDecoder,
    encode_frame,
    frame_type_of,
)
from aigtool.live.lines import json_line
from aigtool.live.outputs import check_outputs, prepare_outputs
from aigtool.live.port import SerialLine, open_port
from aigtool.live.snapshots import Snapshots
from aigtool.live.warm import warm_up
from aigtool.pipeline import LiftOff, Pipeline, choose_pose_source
from aigtool.report.provenance import provenance_of_digest
from aigtool.robot.kinematics import LEG_JOINT_NAMES, leg_angles_from_joint_state, prepare_legs_fk

__all__ = ["SERIAL_REORDER_WINDOW_NS", "LiveOptions", "LiveResult", "LiveSession", "run_live",
           "warm_up"]

SERIAL_REORDER_WINDOW_NS = 0
"""The serial stream's order rule (docs/serial-protocol.md, "Order"); ``build`` uses the same."""
_LEG_JOINTS = len(LEG_JOINT_NAMES)
SILENCE_S = 2.0
"""A line without a byte for this long is reported as silent."""
STATUS_EVERY_S = 0.5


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


@dataclass
class _Stats:
    frames_prev: int = 0
    t_prev: float = field(default_factory=time.monotonic)
    latencies_ms: deque[float] = field(default_factory=lambda: deque(maxlen=20_000))
    decision_ms: list[float] = field(default_factory=list)
    scan_requests_sent: int = 0
    scan_requests_failed: int = 0
    silent_periods: int = 0


class LiveSession:
    """One live session: :meth:`open`, then :meth:`step` until it says stop, then :meth:`finish`.

    :meth:`open` checks and prepares the outputs, warms the kernels up and opens the port, the
    capture and the timing log; :meth:`step` reads what has arrived, applies it and keeps the
    silence watch, the snapshots and the status line; :meth:`close` gives the port, the capture
    and the signal handlers back (it runs even when a step raises); :meth:`finish` applies the
    records still held and writes the final outputs the way ``build`` does. :meth:`run` does
    all of it.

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
    t_start : float, optional
        ``time.perf_counter()`` when the command started (the summary's wall time).
    """

    def __init__(self, opts: LiveOptions, cfg: Config, rules: RuleSet, *,
                 emit: Callable[[str], None], say: Callable[[str], None],
                 status: Callable[[str], None] | None = None,
                 t_start: float | None = None) -> None:
        self.opts = opts
        self.cfg = cfg
        self.rules = rules
        self.emit = emit
        self.say = say
        self.status = status
        self.t0 = time.perf_counter() if t_start is None else t_start
        self.recorder = DecisionRecorder(cfg.footholds)
        self.stats = _Stats()
        self.decoder = StreamDecoder(opts.port)
        self.stop = threading.Event()  # set by SIGINT/SIGTERM
        self.order = RecordOrder(SERIAL_REORDER_WINDOW_NS, CLOCK_RESTART_NS)
        self.sha = hashlib.sha256()
        self.snapshots = Snapshots(opts.out_dir, cfg)
        self.pipe: Pipeline  # made by open(), after the warm-up
        self._line: SerialLine | None = None
        self._capture: IO[bytes] | None = None
        self._open = False
        self._timing: IO[str] | None = None
        # t_ns of a foot frame being applied -> (received, decoded, feed start, its CPU time)
        self._feet_arrival: dict[int, tuple[int, int, int, int]] = {}
        self._newest_t = 0  # the robot time of the newest frame decoded: a scan request's stamp
        self._scans: list[np.ndarray] = []  # centres of the scan requests not yet sent
        self._old_handlers: dict[int, Any] = {}
        self._last_status = self._last_snapshot = 0.0
        self._silent = False
        self._told_finishing = False

    @property
    def line(self) -> SerialLine:
        """Return the serial line (from :meth:`open` on; closed by :meth:`close`)."""
        assert self._line is not None, "the session was never opened"
        return self._line

    def run(self) -> LiveResult:
        """Return the result of the session, run until SIGINT/SIGTERM or a lost port.

        :meth:`open` (whose errors it raises), :meth:`step` until it says stop,
        :meth:`finish`; the port, the capture and the signal handlers are given back whatever
        happens.
        """
        self.open()
        try:
            while self.step():
                pass
            self.close()
            return self.finish()
        finally:
            self.close()
            self.restore_signals()

    # ------------------------------------------------------------ open

    def open(self) -> None:
        """Check and prepare the outputs, warm up, open the port, the capture and the timing log.

        Raises
        ------
        PortError
            The port cannot be opened.
        OutputError
            The output directory or the capture exists (without ``force``) or cannot be written.
        """
        opts = self.opts
        capture_path = opts.capture_path
        check_outputs(opts.out_dir, capture_path, opts.force)
        # Fail fast on a wrong port, before anything is created or compiled; then warm up with
        # the port closed (a UART's few kilobytes of buffer would overflow meanwhile) and open it
        # for good.
        open_port(opts.port, opts.baud).close()
        prepare_outputs(opts.out_dir, capture_path, opts.force)
        self.say(f"reading {opts.port} at {opts.baud} baud; recording to {capture_path}; "
                 "Ctrl-C to stop")
        if grid_kernels_cold():
            self.say("compiling the grid kernels (once)")
        warm_up(self.rules)
        port = open_port(opts.port, opts.baud)
        try:
            capture = capture_path.open("wb")
        except OSError as exc:
            port.close()
            raise OutputError(f"{capture_path}: cannot write: {exc.strerror or exc}") from None
        if opts.timing is not None:
            try:
                self._timing = opts.timing.open("w")
            except OSError as exc:
                port.close()
                capture.close()
                raise OutputError(f"{opts.timing}: cannot write: {exc.strerror or exc}") \
                    from None
            self._timing.write("kind,t_ns,type,recv_mono_ns,picked_mono_ns,start_mono_ns,"
                               "done_mono_ns,start_cpu_ns,done_cpu_ns\n")
        self._capture = capture
        self._line = SerialLine(opts.port, opts.baud, opts.reconnect_s, port, capture, self.say,
                                self.stop)
        self.pipe = Pipeline(self.cfg, self.rules,
                             pose_source=choose_pose_source(self.cfg.pose.source, False, False),
                             on_liftoff=self._on_liftoff)
        self._open = True
        self._old_handlers = {s: signal.signal(s, self._on_signal)
                              for s in (signal.SIGINT, signal.SIGTERM)}
        # Everything alive now (modules, the warmed-up kernels, the configuration) is moved out
        # of the cyclic collector's sight, so that its full collections stay short during the
        # session.
        gc.collect()
        gc.freeze()
        self._last_status = self._last_snapshot = time.monotonic()

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.stop.set()
        # A second Ctrl-C stops at once (outputs stay as they were: complete or absent).
        signal.signal(signal.SIGINT, signal.default_int_handler)

    # ------------------------------------------------------------ step

    def step(self) -> bool:
        """Read and apply what has arrived; return False once the session is to end.

        The session ends on SIGINT/SIGTERM (:attr:`stop`) or when the port is lost for good.
        """
        if self.stop.is_set():
            return False
        line = self.line
        data = line.read(0.05)
        if data is None:
            return False
        if data:
            self._take(data, time.monotonic_ns())
            self._apply(self.order.ready())
        now = time.monotonic()
        self._watch_silence(now - line.last_byte_mono)
        opts = self.opts
        if opts.snapshot_every_s > 0 and now - self._last_snapshot >= opts.snapshot_every_s:
            self._last_snapshot = now
            self._snapshot()
        if self.status is not None and now - self._last_status >= STATUS_EVERY_S:
            self.status(_status_line(self.decoder, self.stats, line.waiting(),
                                     now - self._last_status, len(self.recorder.decisions)))
            self._last_status = now
        return True

    def _take(self, data: bytes, recv_ns: int) -> None:
        """Decode `data` (received at `recv_ns`) and put its records in order."""
        picked = time.monotonic_ns()
        self.sha.update(data)
        push = self.order.push
        newest_t = self._newest_t
        for rec in self.decoder.feed(data):
            push(rec, (recv_ns, picked))
            newest_t = max(newest_t, rec.t_ns)
            if type(rec) is JointState and len(rec.names) >= _LEG_JOINTS:
                self._prepare_soles(rec)
        self._newest_t = newest_t

    def _prepare_soles(self, rec: JointState) -> None:
        """Compute a joint sample's soles now, while the order rule holds it; return None.

        The records of a control tick wait for the next tick's frame; the foot frame that
        lifts a leg comes after the joint frame, and its decision waits for the soles
        (robot.kinematics.legs_fk keeps them: the same bits).
        """
        try:
            angles = leg_angles_from_joint_state(rec.names, rec.position_rad)
        except ValueError:
            return  # not every leg joint: the pipeline does not take it either
        prepare_legs_fk(angles, self.pipe.model.legs)

    def _apply(self, items: list[tuple[Record, Any]], at_end: bool = False) -> None:
        if not items:
            return
        recs = [r for r, _ in items]
        start = time.monotonic_ns()
        # the loop's own CPU time beside the wall clock (the timing log): a wall-clock gap with
        # no CPU behind it was the scheduler's, not the code's
        start_cpu = time.thread_time_ns() if self._timing is not None else 0
        feet_arrival = self._feet_arrival
        for r, (recv, picked) in items:
            if isinstance(r, FootForce):
                feet_arrival[r.t_ns] = (recv, picked, start, start_cpu)
        # The decisions first: records after the frame's last lift-off (rays of the next
        # frames, when the loop fell behind) are a second feed, after the decisions' lines
        # are out. Any cut of the records gives the same map and decisions (docs/pipeline.md).
        cut = after_last_liftoff(recs, self.pipe.contacts)
        if 0 < cut < len(recs):
            self.pipe.feed(recs[:cut])
            self._send_scan_requests()
            self.pipe.feed(recs[cut:])
        else:
            self.pipe.feed(recs)
        self._send_scan_requests()
        done = time.monotonic_ns()
        # The newest records wait for a later one (the order rule); at the end of the session
        # they are applied when it stops, which says nothing about the latency.
        kind = "frame_at_end" if at_end else "frame"
        timing = self._timing
        done_cpu = time.thread_time_ns() if timing is not None else 0
        for r, (recv, picked) in items:
            ft = frame_type_of(r)
            if ft is None:
                continue
            if not at_end:
                self.stats.latencies_ms.append((done - recv) * 1e-6)
            if timing is not None:
                timing.write(f"{kind},{r.t_ns},{ft},{recv},{picked},{start},{done},{start_cpu},"
                             f"{done_cpu}\n")
        feet_arrival.clear()

    def _on_liftoff(self, pipe: Pipeline, event: LiftOff) -> None:
        recorder, stats = self.recorder, self.stats
        recorder(pipe, event)
        d = recorder.decisions[-1]
        self.emit(json_line(d))  # decision_json_line's bytes, without the row and json.dumps
        done = time.monotonic_ns()
        stamps = self._feet_arrival.get(event.t_ns)
        if stamps is not None:
            stats.decision_ms.append((done - stamps[0]) * 1e-6)
            if self._timing is not None:
                self._timing.write(f"decision,{event.t_ns},{int(FrameType.FEET)},{stamps[0]},"
                                   f"{stamps[1]},{stamps[2]},{done},{stamps[3]},"
                                   f"{time.thread_time_ns()}\n")
        if d.scan_request:  # sent once the lines of every leg lifting in this feed are out
            self._scans.append(d.nominal_m[:2].copy())

    def _send_scan_requests(self) -> None:
        """Write the scan request frames of the decisions made since the last call."""
        if not self._scans:
            return
        stats, line = self.stats, self.line
        for centre in self._scans:
            frame = encode_frame(ScanRequestFrame(self._newest_t, centre,
                                                  self.cfg.footholds.map_size_m))
            if line.send(frame):
                stats.scan_requests_sent += 1
            else:
                stats.scan_requests_failed += 1
        self._scans.clear()

    def _watch_silence(self, gap: float) -> None:
        """Say when the line falls silent (no byte for :data:`SILENCE_S`) and when data is back."""
        if gap >= SILENCE_S and not self._silent:
            self._silent = True
            self.stats.silent_periods += 1
            self.say(f"{self.opts.port}: no data for {gap:.0f} s (is the robot sending?)")
        elif self._silent and gap < SILENCE_S:
            self._silent = False
            self.say(f"{self.opts.port}: data again")

    def _snapshot(self) -> None:
        snapshots = self.snapshots
        failed = snapshots.failed
        if self.pipe.base_map is not None:
            snapshots.start(self.pipe, self._provenance())
        if snapshots.failed > failed:
            self.say(f"{self.opts.out_dir}: a map snapshot could not be written")

    def _provenance(self) -> dict[str, str]:
        return provenance_of_digest(self.sha.hexdigest(), self.cfg, self.rules)

    # ------------------------------------------------------------ close and finish

    def close(self) -> None:
        """Flush and close the capture and the port, restore the signal handlers, wait for the
        snapshot being written (once; later calls do nothing)."""
        if not self._open:
            return
        self._open = False
        line = self.line
        line.flush()
        # A later SIGTERM must not lose the final outputs (docs/live.md "Stopping"): it is only
        # reported while they are written; Ctrl-C gets its usual handler back.
        signal.signal(signal.SIGINT, self._old_handlers[signal.SIGINT])
        signal.signal(signal.SIGTERM, self._on_signal_while_finishing)
        with contextlib.suppress(Exception):
            line.port.close()
        assert self._capture is not None
        self._capture.close()
        self.snapshots.wait()

    def _on_signal_while_finishing(self, signum: int, _frame: Any) -> None:
        if self._told_finishing:
            return
        self._told_finishing = True
        self.say("writing the final outputs; they are complete in a moment (SIGKILL stops "
                 "at once, losing them)")

    def restore_signals(self) -> None:
        """Give SIGTERM its handler from before :meth:`open` back (after :meth:`finish`)."""
        if signal.SIGTERM in self._old_handlers:
            signal.signal(signal.SIGTERM, self._old_handlers.pop(signal.SIGTERM))

    def finish(self) -> LiveResult:
        """Close the session, apply the records still held, write the final outputs.

        Returns
        -------
        LiveResult
            The summary as written, and why the port was lost (None if the session was stopped).
        """
        self.close()
        line = self.line
        for rec in self.decoder.close():
            now_ns = time.monotonic_ns()
            self.order.push(rec, (now_ns, now_ns))
        self._apply(self.order.ready(), at_end=True)
        self._apply(self.order.drain(), at_end=True)
        if self._timing is not None:
            self._timing.close()
        out_dir = self.opts.out_dir
        dstats = self.decoder.stats
        defects = LogDefects(bytes_skipped=dstats.bytes_skipped, crc_errors=dstats.crc_errors,
                             frames_decoded=dstats.frames_decoded)
        for n, what in ((dstats.unknown_frames, "frames of an unknown type or protocol version "
                         "skipped"),
                        (dstats.length_errors, "frame headers with a wrong length rejected"),
                        (dstats.truncated_frames, "frames cut off")):
            if n:
                defects.notes.append(f"{n} {what}")
        final_tmp = out_dir / ".final"
        try:
            summary = self._write_final(final_tmp, defects, line)
        except IngestError as exc:
            if line.lost is None:
                raise
            # Nothing mappable arrived before the port was lost: say both.
            raise IngestError(f"{exc}; {line.lost}") from None
        for member in sorted(final_tmp.iterdir()):
            os.replace(member, out_dir / member.name)
        final_tmp.rmdir()
        remember_latest(out_dir)
        return LiveResult(summary, line.lost)

    def _write_final(self, final_tmp: Path, defects: LogDefects,
                     line: SerialLine) -> dict[str, Any]:
        """Return the summary, after writing every export of the session into `final_tmp`."""
        return write_build(final_tmp, self.pipe, self.recorder, log_path=self.opts.capture_path,
                           log_format="serial", defects=defects, late=self.order.late,
                           prov=self._provenance(), force=True, t0=self.t0,
                           extra=self._live_summary(line),
                           order_counts=OrderCounts(self.order.restarts,
                                                    self.order.stamps_refused))

    def _live_summary(self, line: SerialLine) -> dict[str, Any]:
        """Return the ``live`` section of summary.json."""
        dstats, stats, snapshots = self.decoder.stats, self.stats, self.snapshots
        lat = np.asarray(stats.latencies_ms)
        dec = np.asarray(stats.decision_ms)
        return {"live": {
            "port": self.opts.port, "capture": str(self.opts.capture_path),
            "bytes_received": dstats.bytes_total,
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


def run_live(opts: LiveOptions, cfg: Config, rules: RuleSet, **hooks: Any) -> LiveResult:
    """Return the result of a live session run to its end: ``LiveSession(...).run()``.

    `hooks` are the keyword parameters of :class:`LiveSession` (emit, say, status, t_start).
    """
    return LiveSession(opts, cfg, rules, **hooks).run()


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
