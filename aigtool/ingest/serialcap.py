"""Raw serial captures (the bytes as they came off LAURON's serial line) as a LogReader.

The codec is :mod:`aigtool.ingest.serial`; this module streams a capture file through its
:class:`~aigtool.ingest.serial.StreamDecoder` in blocks, once at open (frame counts, times,
what was skipped) and once per :meth:`SerialCapture.records` call, so that memory stays at one
block of records however long the capture. The "topics" of a capture are its frame types
(``encoders``, ``feet``, ``laser``, ``ir``, ``imu``, ``scan_request``); log time is the frame's
robot timestamp, so records come in stream order, which is log order. :func:`write_capture`
writes one.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import LogReader, LogSummary, TopicInfo
from aigtool.ingest.records import FootForce, Imu, JointState, Range, Record, ScanRequest
from aigtool.ingest.serial import StreamDecoder, encode_records, frame_type_of
from aigtool.ingest.table import RecordTable, Rows

BLOCK_BYTES = 1 << 20

# What the serial line carries; the rest (TF, odometry, scans, clouds) has no frame type.
SERIAL_TYPES = (JointState, FootForce, Range, Imu, ScanRequest)

# What each frame type becomes, for `aigtool info`.
_USES: dict[str, tuple[str, str]] = {
    "encoders": ("JointState", "JointState (18 leg joints + head pan/tilt)"),
    "feet": ("FootForce", "FootForce (6 legs)"),
    "laser": ("Range+JointState", "Range laser (with head pan/tilt)"),
    "ir": ("Range+JointState", "Range ir (with head pan/tilt)"),
    "imu": ("Imu", "Imu"),
    "scan_request": ("ScanRequest", "ScanRequest (host-to-robot, reported)"),
}


class SerialCapture(LogReader):
    """A serial capture file as a :class:`~aigtool.ingest.log.LogReader`.

    Counting the frames of a capture means decoding it; that pass is made only when the
    summary (topics, counts, times, detail) is asked for before :meth:`records` has run, so
    that `aigtool build` decodes a capture once.
    """

    format = "serial"
    # One robot clock stamps every frame and the frames leave in time order
    # (docs/serial-protocol.md, "Order"): nothing is held back for reordering, which is also
    # the rule `aigtool live` applies to the same bytes as they arrive.
    reorder_window_ns = 0
    gathers_times = True

    def __init__(self, path: Path, cfg: Config) -> None:
        super().__init__(path, cfg)
        try:
            path.stat()
        except OSError as exc:
            raise IngestError(f"{path}: cannot read: {exc.strerror}") from None

    def _summarise(self) -> LogSummary:
        # Counting the frames means decoding the capture: done on first use of the summary.
        for _ in self._scan_blocks():
            pass
        assert self._summary is not None
        return self._summary

    def _scan(self) -> Iterator[Record]:
        """Decode the capture, record by record (:meth:`_scan_blocks`)."""
        for block in self._scan_blocks():
            yield from block

    def _scan_blocks(self) -> Iterator[Sequence[Record]]:
        """Decode the capture a block at a time; at the end, set the summary and the defects.

        A block of many frames is a table of columns (ingest/serial/columns.py), whose frames
        are counted a record kind at a time.
        """
        counts: dict[str, int] = {}
        lo: int | None = None
        hi: int | None = None
        dec = StreamDecoder(str(self.path), columns=True)
        for block in self._decode(dec):
            for source, t in frame_times(block):
                counts[source] = counts.get(source, 0) + len(t)
                t_lo, t_hi = int(t.min()), int(t.max())
                lo = t_lo if lo is None or t_lo < lo else lo
                hi = t_hi if hi is None or t_hi > hi else hi
            yield block
        st = dec.stats
        d = self.defects
        d.bytes_skipped, d.crc_errors, d.frames_decoded = (st.bytes_skipped, st.crc_errors,
                                                           st.frames_decoded)
        for n, what in ((st.unknown_frames, "frames of an unknown type or protocol version "
                         "skipped"),
                        (st.length_errors, "frame headers with a wrong length rejected"),
                        (st.truncated_frames, "frames cut off by the end of the capture")):
            if n:
                self.note(f"{n} {what}")
        infos = []
        for source in sorted(counts):
            kind, use = _USES.get(source, ("?", ""))
            infos.append(TopicInfo(source, kind, counts[source], "serial", 1, "protocol", use,
                                   "" if use else "unknown frame type"))
        self._set_summary(LogSummary(
            f"serial capture, {st.frames_decoded:,} frames, {st.bytes_skipped:,} bytes skipped, "
            f"{st.crc_errors:,} CRC errors", infos, lo, hi, sum(counts.values())))

    def _decode(self, dec: StreamDecoder) -> Iterator[Sequence[Record]]:
        try:
            f = open(self.path, "rb")  # noqa: SIM115 - closed in the finally below
        except OSError as exc:
            raise IngestError(f"{self.path}: cannot read: {exc.strerror}") from None
        try:
            while True:
                try:
                    block = f.read(BLOCK_BYTES)
                except OSError as exc:
                    raise IngestError(f"{self.path}: read error at byte "
                                      f"{dec.stats.bytes_total:,}: {exc.strerror}") from None
                if not block:
                    break
                yield dec.feed(block)
            yield dec.close()
        finally:
            f.close()

    def _records(self) -> Iterator[Record]:
        for block in self._record_blocks():
            yield from block

    def _record_blocks(self) -> Iterator[Sequence[Record]]:
        sink = self._times
        for block in self._scan_blocks():
            for source, t in frame_times(block):
                self.topic_usage(source).records += len(t)
                if sink is not None:
                    sink.extend(source, t)
            yield block

    def message_times(self) -> Iterator[tuple[str, int]]:
        """Return an iterator over (frame type, robot time ns) of every frame."""
        for rec in self._scan():
            if frame_type_of(rec) is not None:
                yield rec.source, rec.t_ns


def frame_times(block: Sequence[Record]) -> list[tuple[str, NDArray[np.int64]]]:
    """Return (frame type, robot times) of the frames of `block`, one entry per frame type.

    One record stands for each frame (:func:`~aigtool.ingest.serial.frame_type_of`); a
    table's Rows are one kind of record each, so its first record tells for all of its rows.
    A block holds at most one entry per frame type, its times in stream order.
    """
    if isinstance(block, RecordTable):
        frames = [i for i, p in enumerate(block.parts)
                  if len(p) and frame_type_of(p[0]) is not None]
        if all(isinstance(block.parts[i], Rows) for i in frames):
            t_all = block.t_ns()
            out = []
            for i in frames:
                at = np.flatnonzero(block.part == i)
                if len(at):
                    out.append((block.parts[i][0].source, t_all[at]))
            return out
    times: dict[str, list[int]] = {}
    for rec in block:
        if frame_type_of(rec) is not None:
            times.setdefault(rec.source, []).append(rec.t_ns)
    return [(s, np.asarray(t, dtype=np.int64)) for s, t in times.items()]


def write_capture(records: list[Record], path: Path, cfg: Config) -> None:
    """Write the records the serial line carries (:data:`SERIAL_TYPES`) as a capture at `path`.

    The bytes are :func:`aigtool.ingest.serial.encode_records` of those records, in their
    order; `path` must not exist. `cfg` is unused (the protocol fixes every name).
    """
    data = encode_records([r for r in records if isinstance(r, SERIAL_TYPES)])
    with open(path, "xb") as f:
        f.write(data)
