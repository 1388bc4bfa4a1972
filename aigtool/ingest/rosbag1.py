"""ROS 1 bags (format 2.0): uncompressed, bz2 or lz4 chunks; indexed, or unindexed (scanned).

A small record parser of its own rather than ``rosbags.rosbag1.Reader``, which fails on bags
found in the wild (docs/formats.md lists them): an IndexData record whose ``data_len`` is wrong
(rosbags asserts it equals 12 x count), a bag whose recording was cut off (``index_pos`` 0:
rosbags refuses it), and messages whose chunks overlap in time (rosbags decompresses a chunk
again for every switch between chunks). This reader

- seeks to ``index_pos`` and reads the connection and chunk-info records there (so padding
  before the index, as in PlotJuggler's fake_joint_state.bag, does not matter);
- never needs IndexData: each chunk is decompressed once and its records walked in order
  (:mod:`aigtool.ingest.rosbag1_chunk`; the IndexData after a chunk, where there is one, only
  says where to read its messages as arrays), and chunks are merged by the time ranges of
  their chunk-info records;
- reads an unindexed bag (``index_pos`` 0) by walking its records from the start, sizing
  IndexData records from their ``count`` field, and reports what it skipped at the end;
- refuses the old ``#ROSRECORD V1.2`` format with one line.

Message bytes are decoded by :mod:`aigtool.ingest.ros` (hand-written decoders for the
high-rate types, rosbags' ROS 1 deserialiser with the bag's definitions for the others).
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import BinaryIO

import numpy as np

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.damage import DamageLog, RepeatedMessages, place
from aigtool.ingest.log import (
    Run,
    decompress_chunk,
    fmt_offset,
    merge_run_blocks,
)
from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.ros.names import normalize_msgtype
from aigtool.ingest.ros.reader import RosConnection, RosLogReader
from aigtool.ingest.rosbag1_chunk import index_data_starts, parse_chunk
from aigtool.ingest.rosbag1_records import (
    field_op,
    field_time,
    field_u32,
    field_u64,
    parse_fields,
)

ROSBAG_MAGIC = b"#ROSBAG V2.0\n"
ROSRECORD_MAGIC = b"#ROSRECORD V1.2"

OP_MSG_DATA, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
_NS = 1_000_000_000

# A corrupt length must not make the reader allocate gigabytes.
_MAX_HEADER = 1 << 24

RawMessage = tuple[int, int, bytes]  # (log time ns, connection id, data)


def refuse_v12(path: Path) -> IngestError:
    """Return the error for a bag in the old ``#ROSRECORD V1.2`` format."""
    return IngestError(f"{path}: ROS bag format 1.2 (#ROSRECORD V1.2) is not supported; "
                       "convert it to format 2.0 first (in ROS 1: `rosbag filter OLD.bag "
                       "NEW.bag True`)")


@dataclass(frozen=True)
class _Record:
    op: int
    fields: dict[str, bytes]
    data: bytes
    offset: int
    end: int


@dataclass(frozen=True)
class _Chunk:
    pos: int
    start_ns: int
    end_ns: int
    counts: dict[int, int]


def _alike(c: _Chunk) -> tuple[int, int, tuple[tuple[int, int], ...]]:
    """Return what two copies of one chunk share in the index: time range and counts."""
    return c.start_ns, c.end_ns, tuple(sorted(c.counts.items()))


def _read_record(f: BinaryIO, pos: int, size: int, label: str, *,
                 index_data_fix: bool = False) -> _Record:
    """Read the record at file offset `pos` (header, then data)."""
    f.seek(pos)
    head = f.read(4)
    if len(head) < 4:
        raise IngestError(f"{label}: {fmt_offset(pos)}: file ends inside a record (truncated?)")
    (hlen,) = _U32.unpack(head)
    if hlen > _MAX_HEADER or pos + 4 + hlen + 4 > size:
        raise IngestError(f"{label}: {fmt_offset(pos)}: record header length {hlen:,} runs past "
                          f"the end of the file ({size:,} bytes; truncated or corrupt?)")
    hbuf = f.read(hlen + 4)
    fields = parse_fields(hbuf, 0, hlen, label, pos)
    op = field_op(fields, label, pos)
    (dlen,) = _U32.unpack_from(hbuf, hlen)
    if index_data_fix and op == OP_INDEX_DATA:
        # Some writers store a wrong data_len here; the entries are 12 bytes each.
        dlen = 12 * field_u32(fields, "count", label, pos)
    if pos + 8 + hlen + dlen > size:
        raise IngestError(f"{label}: {fmt_offset(pos)}: record (op {op}) data of {dlen:,} bytes "
                          f"runs past the end of the file ({size:,} bytes; truncated?)")
    data = f.read(dlen)
    return _Record(op, fields, data, pos, pos + 8 + hlen + dlen)


class Rosbag1Log(RosLogReader):
    """A ROS 1 bag (format 2.0) as a :class:`~aigtool.ingest.log.LogReader`."""

    format = "ros1"
    ros_version = 1

    def __init__(self, path: Path, cfg: Config) -> None:
        super().__init__(path, cfg)
        self.label = str(path)
        self._chunks: list[_Chunk] = []
        self._conn_meta: dict[int, RosConnection] = {}
        self._indexed = True
        self._scan_end = 0
        self.compressions: set[str] = set()
        self.damage = DamageLog(self.label, self.defects, self.strict)
        try:
            with open(path, "rb") as f:
                self.size = f.seek(0, 2)
                self._open(f)
        except OSError as exc:
            raise IngestError(f"{path}: cannot read: {exc.strerror}") from None

    # ------------------------------------------------------------ opening

    def _open(self, f: BinaryIO) -> None:
        f.seek(0)
        magic = f.read(len(ROSBAG_MAGIC))
        if magic.startswith(b"#ROSRECORD"):
            raise refuse_v12(self.path)
        if magic != ROSBAG_MAGIC:
            raise IngestError(f"{self.label}: not a ROS 1 bag (first bytes {magic[:13]!r}, "
                              f"expected {ROSBAG_MAGIC!r})")
        hdr = _read_record(f, len(ROSBAG_MAGIC), self.size, self.label)
        if hdr.op != OP_BAG_HEADER:
            raise IngestError(f"{self.label}: {fmt_offset(13)}: expected the bag header record "
                              f"(op 3), found op {hdr.op}")
        index_pos = field_u64(hdr.fields, "index_pos", self.label, 13)
        conn_count = field_u32(hdr.fields, "conn_count", self.label, 13)
        chunk_count = field_u32(hdr.fields, "chunk_count", self.label, 13)
        if hdr.fields.get("encryptor"):
            raise IngestError(f"{self.label}: encrypted bag ({hdr.fields['encryptor']!r}) is not "
                              "supported")
        if index_pos == 0:
            self._indexed = False
            self._scan_unindexed(f, hdr.end)
            self.note("bag not indexed (index_pos is 0): read by scanning its records")
        else:
            try:
                self._read_index(f, index_pos, conn_count, chunk_count)
            except IngestError as exc:
                if self.strict:
                    raise
                # A bag cut before (or inside) its index: read it as the recorder left it.
                self._chunks, self._indexed = [], False
                self.compressions.clear()
                self.note(f"bag index unreadable ({exc}): read by scanning its records")
                self._scan_unindexed(f, hdr.end)
        self._summarise_open()

    def _read_index(self, f: BinaryIO, index_pos: int, conn_count: int, chunk_count: int) -> None:
        """Read the connection and chunk-info records at `index_pos`."""
        if index_pos > self.size:
            raise IngestError(f"{self.label}: index_pos {index_pos:,} lies past the end of "
                              f"the file ({self.size:,} bytes; truncated?)")
        pos = index_pos
        for i in range(conn_count):
            rec = _read_record(f, pos, self.size, self.label)
            if rec.op != OP_CONNECTION:
                raise IngestError(f"{self.label}: {fmt_offset(pos)}: expected connection "
                                  f"record {i + 1} of {conn_count} (op 7), found op {rec.op}")
            self._add_connection(rec)
            pos = rec.end
        for i in range(chunk_count):
            rec = _read_record(f, pos, self.size, self.label)
            if rec.op != OP_CHUNK_INFO:
                raise IngestError(f"{self.label}: {fmt_offset(pos)}: expected chunk info "
                                  f"record {i + 1} of {chunk_count} (op 6), found op "
                                  f"{rec.op}")
            self._chunks.append(self._chunk_info(rec))
            pos = rec.end
        for ch in self._chunks:
            self.compressions.add(self._chunk_header(f, ch.pos))
        self._drop_repeated_chunks(f)

    def _drop_repeated_chunks(self, f: BinaryIO) -> None:
        """Read once a chunk the index lists twice, or whose bytes repeat another chunk's (only
        chunks of the same time range and counts can: just those are read to compare)."""
        unique = sorted({c.pos: c for c in self._chunks}.values(), key=lambda c: c.pos)
        if len(unique) < len(self._chunks):
            self.note(f"{len(self._chunks) - len(unique)} chunk info record(s) repeat another: "
                      "read once")
        twins = Counter(_alike(c) for c in unique)
        self._chunks = [c for c in unique
                        if twins[_alike(c)] == 1 or not self._repeats_a_chunk(f, c.pos)]

    def _repeats_a_chunk(self, f: BinaryIO, pos: int) -> bool:
        try:
            data = _read_record(f, pos, self.size, self.label).data
        except IngestError:  # reported when the chunk is read
            return False
        return self.damage.repeated(data, pos, "chunk")

    def _summarise_open(self) -> None:
        self._chunks.sort(key=lambda c: (c.start_ns, c.pos))
        counts: dict[int, int] = {}
        for ch in self._chunks:
            for cid, n in ch.counts.items():
                counts[cid] = counts.get(cid, 0) + n
        unknown = sorted(set(counts) - set(self._conn_meta))
        if unknown:
            raise IngestError(f"{self.label}: chunk index counts messages of connection "
                              f"{unknown[0]}, which no connection record defines")
        self.connections = [
            RosConnection(c.key, c.topic, c.msgtype, c.encoding, c.definition,
                          c.definition_format, c.digest, counts.get(c.key, 0))
            for c in sorted(self._conn_meta.values(), key=lambda c: c.key)]
        nonempty = [c for c in self._chunks if sum(c.counts.values())]
        start_ns = min(c.start_ns for c in nonempty) if nonempty else None
        end_ns = max(c.end_ns for c in nonempty) if nonempty else None
        comp = ", ".join(sorted(self.compressions)) or "no chunks"
        how = "indexed" if self._indexed else "not indexed: read by scanning its records"
        detail = (f"ROS 1 bag v2.0, {len(self._chunks)} chunk"
                  f"{'s' if len(self._chunks) != 1 else ''} ({comp}), {how}")
        self._finish_open(detail, start_ns, end_ns, sum(counts.values()))

    def _add_connection(self, rec: _Record) -> None:
        cid = field_u32(rec.fields, "conn", self.label, rec.offset)
        topic_b = rec.fields.get("topic")
        if topic_b is None:
            raise IngestError(f"{self.label}: {fmt_offset(rec.offset)}: connection record "
                              "without a topic")
        inner = parse_fields(rec.data, 0, len(rec.data), self.label, rec.offset)
        msgtype = inner.get("type", b"").decode("utf-8", "replace")
        self._conn_meta.setdefault(cid, RosConnection(
            cid, topic_b.decode("utf-8", "replace"), normalize_msgtype(msgtype), "ros1",
            inner.get("message_definition", b"").decode("utf-8", "replace"), "ros1msg",
            inner.get("md5sum", b"").decode("latin-1")))

    def _chunk_info(self, rec: _Record) -> _Chunk:
        ver = field_u32(rec.fields, "ver", self.label, rec.offset)
        if ver != 1:
            raise IngestError(f"{self.label}: {fmt_offset(rec.offset)}: chunk info version {ver} "
                              "is not supported (expected 1)")
        chunk_pos = field_u64(rec.fields, "chunk_pos", self.label, rec.offset)
        if chunk_pos >= self.size:
            raise IngestError(f"{self.label}: {fmt_offset(rec.offset)}: chunk_pos {chunk_pos:,} "
                              f"lies past the end of the file")
        count = field_u32(rec.fields, "count", self.label, rec.offset)
        if len(rec.data) < 8 * count:
            raise IngestError(f"{self.label}: {fmt_offset(rec.offset)}: chunk info holds "
                              f"{len(rec.data)} bytes for {count} connections")
        counts: dict[int, int] = {}
        for i in range(count):
            cid, n = _TIME.unpack_from(rec.data, 8 * i)
            counts[cid] = counts.get(cid, 0) + n
        start = field_time(rec.fields, "start_time", self.label, rec.offset)
        end = field_time(rec.fields, "end_time", self.label, rec.offset)
        return _Chunk(chunk_pos, start, end, counts)

    def _scan_unindexed(self, f: BinaryIO, pos: int) -> None:
        """Walk the records of a bag whose index was never written; build the chunk list."""
        while pos < self.size:
            try:
                rec = _read_record(f, pos, self.size, self.label, index_data_fix=True)
            except IngestError as exc:
                # The recorder was killed: an incomplete last record is what such a bag ends in.
                skipped = self.size - pos
                self.defects.bytes_skipped += skipped
                self.note(f"recording interrupted?: the last {skipped:,} bytes "
                          f"from {fmt_offset(pos)} are not a complete record ({exc})")
                break
            if rec.op == OP_CONNECTION:
                self._add_connection(rec)
            elif rec.op == OP_CHUNK and not self.damage.repeated(rec.data, pos, "chunk"):
                try:
                    msgs = self._chunk_messages(f, pos)
                except IngestError as exc:  # one bad chunk: skip it, report it, go on
                    self.damage.report(pos, rec.end - pos, place(exc, self.label))
                    msgs = RawBatch.empty()
                counts = dict(Counter(msgs.key.tolist()))
                if len(msgs):
                    self._chunks.append(_Chunk(pos, int(msgs.log_ns.min()),
                                               int(msgs.log_ns.max()), counts))
            pos = rec.end

    def _chunk_header(self, f: BinaryIO, pos: int) -> str:
        """Return the compression of the chunk record at `pos`, reading its header only."""
        f.seek(pos)
        head = f.read(4)
        (hlen,) = _U32.unpack(head) if len(head) == 4 else (-1,)
        if hlen < 0 or hlen > _MAX_HEADER or pos + 8 + hlen > self.size:
            raise IngestError(f"{self.label}: {fmt_offset(pos)}: chunk record header runs past "
                              f"the end of the file (truncated?)")
        fields = parse_fields(f.read(hlen), 0, hlen, self.label, pos)
        op = field_op(fields, self.label, pos)
        if op != OP_CHUNK:
            raise IngestError(f"{self.label}: {fmt_offset(pos)}: chunk info points at op {op}, "
                              "expected a chunk record (op 5)")
        return fields.get("compression", b"").decode("latin-1")

    # ------------------------------------------------------------ messages

    def _chunk_messages(self, f: BinaryIO, pos: int, ch: _Chunk | None = None) -> RawBatch:
        """Return the messages of the chunk record at `pos`, in record order.

        With `ch` (its chunk info), the IndexData records after the chunk are read too: their
        message places are the hints of :func:`~aigtool.ingest.rosbag1_chunk.parse_chunk`.
        """
        rec = _read_record(f, pos, self.size, self.label)
        if rec.op != OP_CHUNK:
            raise IngestError(f"{self.label}: {fmt_offset(pos)}: chunk info points at op "
                              f"{rec.op}, expected a chunk record (op 5)")
        hints = None
        if ch is not None and ch.counts:
            # the IndexData records (about 55 bytes of header each, 12 per message) follow
            want = 96 * len(ch.counts) + 12 * sum(ch.counts.values())
            index = f.read(max(0, min(want, self.size - rec.end)))  # never past the file
            hints = index_data_starts(index, len(ch.counts))
        compression = rec.fields.get("compression", b"").decode("latin-1")
        size = field_u32(rec.fields, "size", self.label, pos)
        self.compressions.add(compression)
        buf = decompress_chunk(self.label, pos, compression, rec.data, size, raw="none",
                               codecs=("bz2", "lz4"))

        def add_connection(fields: dict[str, bytes], data: bytes) -> None:
            self._add_connection(_Record(OP_CONNECTION, fields, data, pos, 0))

        return parse_chunk(buf, pos, self.label, add_connection, hints)

    def _checked_chunk(self, f: BinaryIO, ch: _Chunk) -> RawBatch:
        try:
            return self._checked_chunk_messages(f, ch)
        except IngestError as exc:  # one bad chunk: skip it, report it, go on
            try:
                nbytes = _read_record(f, ch.pos, self.size, self.label).end - ch.pos
            except IngestError:
                nbytes = 0
            self.damage.report(ch.pos, nbytes, place(exc, self.label),
                               span=(ch.start_ns, ch.end_ns))
            return []

    def _unrepeated_chunk(self, f: BinaryIO, ch: _Chunk, repeats: RepeatedMessages,
                          later_start_ns: int | None) -> RawBatch:
        return repeats.take(ch.pos, self._checked_chunk(f, ch), ch.start_ns, later_start_ns)

    def _checked_chunk_messages(self, f: BinaryIO, ch: _Chunk) -> RawBatch:
        msgs = self._chunk_messages(f, ch.pos, ch)
        if len(msgs) != sum(ch.counts.values()):
            self.note(f"chunk at {fmt_offset(ch.pos)} holds {len(msgs)} messages, its chunk info "
                      f"counts {sum(ch.counts.values())}")
        t, keys = msgs.log_ns, msgs.key
        bad_t = (t < ch.start_ns) | (t > ch.end_ns)
        known = np.sort(np.fromiter(self._conn_meta, dtype=np.int64))
        bad_k = (known[np.minimum(np.searchsorted(known, keys), len(known) - 1)] != keys
                 if len(known) else np.ones(len(keys), dtype=np.bool_))
        bad = np.flatnonzero(bad_t | bad_k)
        if len(bad):
            i = int(bad[0])
            if bad_t[i]:
                raise IngestError(f"{self.label}: chunk at {fmt_offset(ch.pos)}: message "
                                  f"time {int(t[i])} ns lies outside the chunk's indexed range "
                                  f"[{ch.start_ns}, {ch.end_ns}]")
            raise IngestError(f"{self.label}: chunk at {fmt_offset(ch.pos)}: message "
                              f"on connection {int(keys[i])}, which no connection record "
                              f"defines")
        return msgs.sorted_by_time()

    def _raw(self) -> Iterator[RawMessage]:
        for block in self._raw_blocks():
            yield from block

    def _raw_blocks(self) -> Iterator[Sequence[RawMessage]]:
        try:
            f = open(self.path, "rb")  # noqa: SIM115 - closed in the finally below
        except OSError as exc:
            raise IngestError(f"{self.path}: cannot read: {exc.strerror}") from None
        repeats = RepeatedMessages(self.damage)
        chunks = self._chunks
        try:
            runs = (Run(c.start_ns, c.end_ns, partial(self._unrepeated_chunk, f, c, repeats,
                                                      chunks[i + 1].start_ns
                                                      if i + 1 < len(chunks) else None))
                    for i, c in enumerate(chunks))
            yield from merge_run_blocks(runs, _log_time)
        finally:
            f.close()


def _log_time(m: RawMessage) -> int:
    return m[0]
