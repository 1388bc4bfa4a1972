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

from collections.abc import Iterator
from pathlib import Path

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import LogReader, LogSummary, TopicInfo
from aigtool.ingest.records import FootForce, Imu, JointState, Range, Record, ScanRequest
from aigtool.ingest.serial import StreamDecoder, encode_records, frame_type_of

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
        for _ in self._scan():
            pass
        assert self._summary is not None
        return self._summary

    def _scan(self) -> Iterator[Record]:
        """Decode the capture; at the end, set the summary and the defect counts."""
        counts: dict[str, int] = {}
        lo: int | None = None
        hi: int | None = None
        dec = StreamDecoder(str(self.path))
        for rec in self._decode(dec):
            if frame_type_of(rec) is not None:
                counts[rec.source] = counts.get(rec.source, 0) + 1
                t = rec.t_ns
                lo = t if lo is None or t < lo else lo
                hi = t if hi is None or t > hi else hi
            yield rec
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

    def _decode(self, dec: StreamDecoder) -> Iterator[Record]:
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
                yield from dec.feed(block)
            yield from dec.close()
        finally:
            f.close()

    def _records(self) -> Iterator[Record]:
        sink = self._times
        for rec in self._scan():
            if frame_type_of(rec) is not None:
                self.topic_usage(rec.source).records += 1
                if sink is not None:
                    sink.add(rec.source, rec.t_ns)
            yield rec

    def message_times(self) -> Iterator[tuple[str, int]]:
        """Return an iterator over (frame type, robot time ns) of every frame."""
        for rec in self._scan():
            if frame_type_of(rec) is not None:
                yield rec.source, rec.t_ns


def write_capture(records: list[Record], path: Path, cfg: Config) -> None:
    """Write the records the serial line carries (:data:`SERIAL_TYPES`) as a capture at `path`.

    The bytes are :func:`aigtool.ingest.serial.encode_records` of those records, in their
    order; `path` must not exist. `cfg` is unused (the protocol fixes every name).
    """
    data = encode_records([r for r in records if isinstance(r, SERIAL_TYPES)])
    with open(path, "xb") as f:
        f.write(data)
