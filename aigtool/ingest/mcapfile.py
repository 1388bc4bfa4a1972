"""MCAP files: chunked or not, indexed or not, lz4 or zstd, ros2msg / ros2idl / ros1msg schemas.

The summary section (schemas, channels, statistics, chunk indexes) is read with the ``mcap``
library's seeking reader (``make_reader(...).get_summary()``). Messages are then read chunk by
chunk, each chunk decompressed once and its messages found as offsets into it, at the places
its MessageIndex records give (:mod:`aigtool.ingest.mcap_chunk`, a
:class:`~aigtool.ingest.rawbatch.RawBatch` per chunk): the library's per-message heap ran at
~65-80k messages/s here, too slow for the ingest budget (see docs/formats.md). A file without
a summary or without chunk indexes (written unindexed, or cut off before its footer) is read
by a linear scan of its records. Either way, messages come out in
log-time order: chunks whose time ranges overlap are merged, and an unindexed file whose
messages are out of order is sorted in memory.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.damage import DamageLog, place
from aigtool.ingest.log import (
    Run,
    decompress_chunk,
    fmt_offset,
    merge_run_blocks,
)
from aigtool.ingest.mcap_chunk import message_index_starts, parse_chunk
from aigtool.ingest.mcap_records import (
    MCAP_MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_SCHEMA,
    Channel,
    RawMessage,
    RecordBody,
    Schema,
    parse_channel,
    parse_schema,
)
from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.records import LogDefects
from aigtool.ingest.ros.names import normalize_msgtype
from aigtool.ingest.ros.reader import RosConnection, RosLogReader

_OPLEN = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_LOOSE_BLOCK = 8192  # messages outside chunks handed on together
_CHUNK = struct.Struct("<QQQI")
_STAMPS = struct.Struct("<QQ")  # a Chunk's message start and end time


@dataclass(frozen=True)
class _ChunkRef:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    index_offset: int = 0  # where its MessageIndex records lie (0: none known)
    index_length: int = 0


class McapContainer:
    """One MCAP file's schemas, channels, counts and messages, independent of ROS.

    Parameters
    ----------
    source : Path or bytes
        The file, or its content (a decompressed rosbag2 storage file).
    label : str
        How errors name the file.

    Attributes
    ----------
    profile, library : str
        From the Header record.
    schemas, channels : dict
        By id.
    counts : dict of int to int
        Messages per channel id.
    start_ns, end_ns : int or None
        Log time of the first and last message.
    indexed : bool
        Whether messages are read through the chunk indexes of the summary.
    compressions : set of str
        Chunk compressions seen (empty string: uncompressed).
    chunk_count : int
        Number of chunks.
    """

    def __init__(self, source: Path | bytes, label: str, *, defects: LogDefects | None = None,
                 strict: bool = False) -> None:
        self.source = source
        self.damage = DamageLog(label, defects if defects is not None else LogDefects(), strict)
        self.label = label
        self.profile = ""
        self.library = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.indexed = False
        self.compressions: set[str] = set()
        self.chunk_count = 0
        self.summary_problem = ""
        self._chunks: list[_ChunkRef] = []
        self._sorted = True
        with self._open() as f:
            self.size = f.seek(0, io.SEEK_END)
            f.seek(0)
            head = f.read(8)
            if head != MCAP_MAGIC:
                raise IngestError(f"{label}: not an MCAP file (first bytes {head.hex(' ')}, "
                                  f"expected {MCAP_MAGIC.hex(' ')})")
            self._read_header(f)
            if not self._read_summary(f):
                self._scan(f, collect=False)

    # ------------------------------------------------------------ opening

    def _open(self) -> BinaryIO:
        if isinstance(self.source, bytes):
            return io.BytesIO(self.source)
        try:
            return open(self.source, "rb")  # noqa: SIM115 - closed by the callers' with blocks
        except OSError as exc:
            raise IngestError(f"{self.label}: cannot read: {exc.strerror}") from None

    def _read_header(self, f: BinaryIO) -> None:
        rec = f.read(9)
        if len(rec) < 9:
            raise IngestError(f"{self.label}: {fmt_offset(8 + len(rec))}: file ends inside the "
                              "Header record")
        op, length = _OPLEN.unpack(rec)
        if op != OP_HEADER:
            raise IngestError(f"{self.label}: {fmt_offset(8)}: expected a Header record (op 1), "
                              f"found op {op}")
        body = f.read(min(length, 1 << 20))
        b = RecordBody(body, 17, self.label)
        self.profile = b.string("header profile")
        self.library = b.string("header library")

    def _read_summary(self, f: BinaryIO) -> bool:
        """Read the summary with the mcap library; return False when the file needs a scan."""
        from mcap.reader import make_reader

        try:
            f.seek(0)
            summary = make_reader(f).get_summary()
        except Exception as exc:  # noqa: BLE001 - no readable footer: fall back to scanning
            self.summary_problem = f"no readable summary ({' '.join(str(exc).split())[:80]})"
            return False
        if summary is None:
            self.summary_problem = "no summary section"
            return False
        if not summary.chunk_indexes:
            self.summary_problem = "no chunk index"
            return False
        if not summary.channels:
            self.summary_problem = "summary without channels"
            return False
        for s in summary.schemas.values():
            self.schemas[s.id] = Schema(s.id, s.name, s.encoding, bytes(s.data))
        for c in summary.channels.values():
            self.channels[c.id] = Channel(c.id, c.schema_id, c.topic, c.message_encoding,
                                          dict(c.metadata))
        refs = []
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length > self.size:
                raise IngestError(f"{self.label}: chunk index points at "
                                  f"{fmt_offset(ci.chunk_start_offset)} + {ci.chunk_length:,} "
                                  f"bytes, past the end of the file ({self.size:,} bytes)")
            at = min(ci.message_index_offsets.values(), default=0)
            if at + ci.message_index_length > self.size:  # not where the index says: no hints
                at = 0
            refs.append(_ChunkRef(ci.message_start_time, ci.message_end_time,
                                  ci.chunk_start_offset, ci.chunk_length, at,
                                  ci.message_index_length if at else 0))
            self.compressions.add(ci.compression)
        unique = list({r.offset: r for r in refs}.values())
        if len(unique) < len(refs):  # a chunk indexed twice is read once
            self.damage.defects.notes.append(f"{len(refs) - len(unique)} chunk index "
                                             "record(s) repeat another: read once")
        unique.sort(key=lambda r: (r.start_ns, r.offset))
        self._chunks = refs = unique
        self.chunk_count = len(refs)
        self.indexed = True
        stats = summary.statistics
        if stats is not None and stats.message_count == sum(stats.channel_message_counts.values()):
            self.counts = {k: v for k, v in stats.channel_message_counts.items() if v}
            if stats.message_count:
                self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        else:
            self._count_from_chunks(f)
        return True

    def _count_from_chunks(self, f: BinaryIO) -> None:
        counts: dict[int, int] = {}
        lo, hi = None, None
        for ref in self._chunks:
            msgs = self._chunk_messages(f, ref)
            if not len(msgs):
                continue
            for cid, k in Counter(msgs.key.tolist()).items():
                counts[cid] = counts.get(cid, 0) + k
            first, last = int(msgs.log_ns.min()), int(msgs.log_ns.max())
            lo = first if lo is None or first < lo else lo
            hi = last if hi is None or last > hi else hi
        self.counts, self.start_ns, self.end_ns = counts, lo, hi

    # ------------------------------------------------------------ chunks

    def _chunk_records(self, f: BinaryIO, ref: _ChunkRef
                       ) -> tuple[bytes, int, NDArray[np.int64] | None]:
        """Return a chunk's records, its offset and the message starts its index gives."""
        f.seek(ref.offset)
        follows = ref.index_length and ref.index_offset == ref.offset + ref.length
        rec = f.read(ref.length + (ref.index_length if follows else 0))
        index, rec = rec[ref.length:], rec[:ref.length]
        if ref.index_length and not follows:
            f.seek(ref.index_offset)
            index = f.read(ref.index_length)
        hints = message_index_starts(index) if len(index) == ref.index_length else None
        if len(rec) < ref.length:
            raise IngestError(f"{self.label}: chunk at {fmt_offset(ref.offset)}: file ends after "
                              f"{len(rec):,} of {ref.length:,} bytes")
        op, length = _OPLEN.unpack_from(rec, 0)
        if op != OP_CHUNK or length + 9 > ref.length:
            raise IngestError(f"{self.label}: {fmt_offset(ref.offset)}: chunk index points at "
                              f"op {op} of {length:,} bytes, expected a Chunk record")
        if self.damage.repeated(rec[9:9 + length], ref.offset, "chunk"):
            return b"", ref.offset, None
        return (*self._chunk_body(rec[9:9 + length], ref.offset), hints)

    def _chunk_body(self, body: bytes, offset: int) -> tuple[bytes, int]:
        b = RecordBody(body, offset + 9, self.label)
        b.u64("chunk start time")
        b.u64("chunk end time")
        size = b.u64("chunk uncompressed size")
        crc = b.u32("chunk CRC")
        compression = b.string("chunk compression")
        n = b.u64("chunk records length")
        data = b.blob(n, "chunk records")
        records = decompress_chunk(self.label, offset, compression, data, size, raw="",
                                   codecs=("zstd", "lz4"))
        if crc and zlib.crc32(records) != crc:
            raise IngestError(f"{self.label}: chunk at {fmt_offset(offset)}: CRC mismatch "
                              f"(stored {crc:#010x}, computed {zlib.crc32(records):#010x})")
        self.compressions.add(compression)
        return records, offset

    def _parse_chunk(self, records: bytes, offset: int,
                     hints: NDArray[np.int64] | None = None) -> RawBatch:
        """Return the messages of a decompressed chunk; learn its schemas and channels.

        `hints`: where its MessageIndex records say the messages start
        (:func:`~aigtool.ingest.mcap_chunk.parse_chunk`).
        """
        return parse_chunk(records, offset, self.label, self._learn, hints)

    def _learn(self, op: int, body: bytes, offset: int) -> None:
        if op == OP_SCHEMA:
            s = parse_schema(RecordBody(body, offset, self.label))
            self.schemas.setdefault(s.id, s)
        else:
            c = parse_channel(RecordBody(body, offset, self.label))
            self.channels.setdefault(c.id, c)

    def _chunk_messages(self, f: BinaryIO, ref: _ChunkRef) -> RawBatch:
        try:
            msgs = self._parse_chunk(*self._chunk_records(f, ref))
            t = msgs.log_ns
            bad = (t < ref.start_ns) | (t > ref.end_ns)
            if bad.any():
                first = int(t[int(np.flatnonzero(bad)[0])])
                raise IngestError(f"{self.label}: chunk at {fmt_offset(ref.offset)}: message "
                                  f"log time {first} ns lies outside the chunk's indexed range "
                                  f"[{ref.start_ns}, {ref.end_ns}]")
        except IngestError as exc:  # one bad chunk: skip it, report it, go on
            self.damage.report(ref.offset, ref.length, self._place(exc),
                               crc="CRC mismatch" in str(exc), span=(ref.start_ns, ref.end_ns))
            return RawBatch.empty()
        return msgs.sorted_by_time()

    def _place(self, exc: IngestError) -> str:
        return place(exc, self.label)

    # ------------------------------------------------------------ linear scan

    def _scan(self, f: BinaryIO, *, collect: bool) -> list[RawMessage]:
        """Walk every record from the magic to the footer; count (and collect) messages."""
        msgs: list[RawMessage] = []
        counts: dict[int, int] = {}
        lo: int | None = None
        hi: int | None = None
        last = -1
        ordered = True
        chunks = 0
        for is_chunk, batch in self._walk(f):
            chunks += is_chunk
            for t, cid, _ in batch:
                counts[cid] = counts.get(cid, 0) + 1
                if t < last:
                    ordered = False
                last = t
                lo = t if lo is None or t < lo else lo
                hi = t if hi is None or t > hi else hi
            if collect:
                msgs.extend(batch)
        self.counts, self.start_ns, self.end_ns = counts, lo, hi
        self.chunk_count = chunks
        self._sorted = ordered
        return msgs

    def _walk(self, f: BinaryIO) -> Iterator[tuple[bool, list[RawMessage]]]:
        """Yield (is a chunk, messages) record by record up to the footer or the damage.

        A cut file gives every complete record before the cut; a chunk that does not check
        (CRC, compression, records) is skipped; both are reported in the defects (strict mode:
        refused).
        """
        f.seek(8)
        pos = 8
        while True:
            head = f.read(9)
            if len(head) < 9:
                what = ("file ends without a Footer record (truncated?)" if not head else
                        "file ends inside a record header (truncated?)")
                self.damage.report(pos, len(head), f"{fmt_offset(pos)}: {what}")
                return
            op, length = _OPLEN.unpack(head)
            if pos + 9 + length > self.size:
                part = f.read(16)
                span = _STAMPS.unpack(part) if op == OP_CHUNK and len(part) == 16 else None
                self.damage.report(pos, self.size - pos, f"{fmt_offset(pos)}: record (op {op}) "
                                   f"of {length:,} bytes runs past the end of the file "
                                   f"({self.size:,} bytes; truncated?)", span=span)
                return
            body = f.read(length)
            if op == OP_FOOTER:
                if f.read(8) != MCAP_MAGIC:
                    end = pos + 9 + length
                    self.damage.report(end, self.size - end, f"{fmt_offset(end)}: expected the "
                                       "closing MCAP magic after the Footer")
                return
            batch = self._walk_record(op, body, pos)
            if batch:
                known = [m for m in batch if m[1] in self.channels]
                if len(known) < len(batch):
                    cid = next(m[1] for m in batch if m[1] not in self.channels)
                    self.damage.report(pos, 0, f"{fmt_offset(pos)}: message on channel {cid}, "
                                       "which no Channel record defines")
                    batch = known
            if op == OP_CHUNK or batch:
                yield op == OP_CHUNK, batch
            pos += 9 + length

    def _walk_record(self, op: int, body: bytes, pos: int) -> list[RawMessage]:
        """Return the messages of one record of the linear scan; learn schemas and channels."""
        try:
            if op == OP_CHUNK:
                if self.damage.repeated(body, pos, "chunk"):
                    return []
                return list(self._parse_chunk(*self._chunk_body(body, pos)))
            if op == OP_MESSAGE:
                if len(body) < 22:
                    raise IngestError(f"{self.label}: {fmt_offset(pos)}: Message record is "
                                      f"{len(body)} bytes long")
                if self.damage.repeated(body, pos, "Message"):
                    return []
                cid, _seq, log_ns, _pub = _MSG.unpack_from(body, 0)
                return [(log_ns, cid, body[22:])]
            if op == OP_SCHEMA:
                s = parse_schema(RecordBody(body, pos + 9, self.label))
                self.schemas.setdefault(s.id, s)
            elif op == OP_CHANNEL:
                c = parse_channel(RecordBody(body, pos + 9, self.label))
                self.channels.setdefault(c.id, c)
        except IngestError as exc:  # one bad record: skip it, report it, go on
            span = _STAMPS.unpack_from(body) if op == OP_CHUNK and len(body) >= 16 else None
            self.damage.report(pos, 9 + len(body), self._place(exc),
                               crc="CRC mismatch" in str(exc), span=span)
        return []

    # ------------------------------------------------------------ messages

    def messages(self) -> Iterator[RawMessage]:
        """Return an iterator over (log time ns, channel id, data) in log-time order."""
        for block in self.message_blocks():
            yield from block

    def message_blocks(self) -> Iterator[Sequence[RawMessage]]:
        """Return the messages of :meth:`messages`, in the same order, in blocks.

        A block is a :class:`~aigtool.ingest.rawbatch.RawBatch` (a chunk, or chunks that
        overlap in time, merged) or, for a file read by a linear scan, a list of tuples.
        """
        with self._open() as f:
            if self.indexed:
                runs = (Run(r.start_ns, r.end_ns, partial(self._chunk_messages, f, r))
                        for r in self._chunks)
                yield from merge_run_blocks(runs, _log_time)
            elif self._sorted:
                yield from self._scan_stream(f)
            else:
                yield sorted(self._scan(f, collect=True), key=_log_time)

    def _scan_stream(self, f: BinaryIO) -> Iterator[list[RawMessage]]:
        # The scan at open found the messages in order: stream them chunk by chunk (loose
        # messages between chunks gathered in lists of up to _LOOSE_BLOCK).
        loose: list[RawMessage] = []
        for is_chunk, batch in self._walk(f):
            if is_chunk:
                if loose:
                    yield loose
                    loose = []
                yield batch
            else:
                loose.extend(batch)
                if len(loose) >= _LOOSE_BLOCK:
                    yield loose
                    loose = []
        if loose:
            yield loose

    @property
    def detail(self) -> str:
        """Return one line on the container: profile, chunks, compression, indexing, writer."""
        comp = ", ".join(sorted(c or "uncompressed" for c in self.compressions)) or "no chunks"
        parts = [f"profile {self.profile or '(none)'}",
                 f"{self.chunk_count} chunk{'s' if self.chunk_count != 1 else ''} ({comp})"
                 if self.chunk_count else "no chunks (loose messages)",
                 "indexed" if self.indexed else f"read by linear scan: {self.summary_problem}",
                 f"written by {self.library or 'unknown'}"]
        return ", ".join(parts)

    def connections(self, key_base: int = 0) -> list[RosConnection]:
        """Return one RosConnection per channel; keys are ``key_base + channel id``."""
        out = []
        for cid in sorted(self.channels):
            ch = self.channels[cid]
            schema = self.schemas.get(ch.schema_id)
            msgtype = normalize_msgtype(schema.name) if schema else ""
            definition = schema.data.decode("utf-8", "replace") if schema else ""
            fmt = schema.encoding if schema else ""
            out.append(RosConnection(key_base + cid, ch.topic, msgtype, ch.message_encoding,
                                     definition, fmt, ch.metadata.get("topic_type_hash", ""),
                                     self.counts.get(cid, 0)))
        return out


def _log_time(m: RawMessage) -> int:
    return m[0]


class McapLog(RosLogReader):
    """A plain MCAP file (profile ros2 or ros1) as a :class:`~aigtool.ingest.log.LogReader`."""

    format = "mcap"

    def __init__(self, path: Path, cfg: Config) -> None:
        super().__init__(path, cfg)
        self.container = McapContainer(path, str(path), defects=self.defects,
                                       strict=self.strict)
        self.connections = self.container.connections()
        self.ros_version = 1 if any(c.encoding == "ros1" for c in self.connections) else 2
        c = self.container
        self._finish_open(f"MCAP, {c.detail}", c.start_ns, c.end_ns, sum(c.counts.values()))

    def _raw(self) -> Iterator[tuple[int, int, bytes]]:
        return self.container.messages()

    def _raw_blocks(self) -> Iterator[Sequence[tuple[int, int, bytes]]]:
        return self.container.message_blocks()
