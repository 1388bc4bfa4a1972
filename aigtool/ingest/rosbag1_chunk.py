"""The records of one decompressed ROS 1 bag chunk, as a :class:`~aigtool.ingest.rawbatch.RawBatch`.

:func:`parse_chunk` walks the chunk's records in order (each record's header and data lengths
give the next one's place), as :mod:`aigtool.ingest.rosbag1` did record by record. The
IndexData records that follow a chunk in an indexed bag say where each of its messages
starts: with them, the message records there are checked and read as arrays (against the
header layout the walk learnt from the first message, the test the walk applies to every
message after it), and only what lies between them (the connection records) is walked. The
places are hints only; one that does not hold in the chunk's bytes is left to the walk, whose
result is that of the walk from the first byte (docs/performance.md, "Reading: messages as
offsets").
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from aigtool.errors import IngestError
from aigtool.ingest.log import fmt_offset
from aigtool.ingest.rawbatch import RawBatch, gaps_between, windows
from aigtool.ingest.rosbag1_records import (
    MSG_HEADER_LEN,
    MessageRecord,
    message_layout,
    parse_fields,
)

I64 = NDArray[np.int64]

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
_NS = 1_000_000_000
_FAST = 4 + MSG_HEADER_LEN + 4  # a message record's bytes before its data, in the learnt layout

AddConnection = Callable[[dict[str, bytes], bytes], None]
"""``add(fields, data)``: take a connection record found in a chunk."""


def index_data_starts(data: bytes, records: int) -> I64 | None:
    """Return the chunk offsets the first `records` IndexData records in `data` give, sorted.

    Reads up to `records` IndexData records (op 4, version 1) from the start of `data`,
    stopping early at anything else; None when none is read (no hints).
    """
    pos, n = 0, len(data)
    parts = []
    for _ in range(records):
        if pos + 4 > n:
            break
        (hlen,) = _U32.unpack_from(data, pos)
        hend = pos + 4 + hlen
        if hend + 4 > n:
            break
        try:
            fields = parse_fields(data, pos + 4, hend, "index", pos)
        except IngestError:
            break
        count = fields.get("count", b"")
        if fields.get("op") != b"\x04" or fields.get("ver") != b"\x01\x00\x00\x00" \
                or len(count) != 4:
            break
        k = _U32.unpack(count)[0]
        dend = hend + 4 + 12 * k
        if dend > n:
            break
        entries = np.frombuffer(data, dtype="<u4", count=3 * k, offset=hend + 4)
        parts.append(entries[2::3].astype(np.int64))
        pos = dend
    if not parts:
        return None
    starts = np.sort(np.concatenate(parts))
    return starts[np.r_[True, starts[1:] != starts[:-1]]] if len(starts) else starts


class ChunkWalk:
    """One chunk's walk: its message columns, and the header layout learnt on the way.

    Parameters
    ----------
    buf : bytes
        The decompressed chunk.
    pos : int
        The chunk record's place in the file, and `label` the file, for errors.
    add_connection : callable
        Takes each connection record found.
    """

    def __init__(self, buf: bytes, pos: int, label: str, add_connection: AddConnection) -> None:
        self.buf = buf
        self.pos = pos
        self.label = label
        self.add_connection = add_connection
        self.layout: tuple[int, int, int] | None = None
        self.fast: MessageRecord | None = None
        self.start: list[int] = []
        self.length: list[int] = []
        self.log_ns: list[int] = []
        self.key: list[int] = []

    def batch(self) -> RawBatch:
        """Return the messages walked, as a batch over the chunk."""
        return RawBatch(self.buf, np.array(self.start, dtype=np.int64),
                        np.array(self.length, dtype=np.int64),
                        np.array(self.log_ns, dtype=np.int64),
                        np.array(self.key, dtype=np.int64))

    def walk(self, i: int, stop: int, *, until_layout: bool = False) -> int:
        """Walk the records from chunk byte `i` until `stop` is reached or passed; return where.

        `until_layout`: stop also after the message the layout is learnt from. Bounds are
        those of the whole chunk.
        """
        buf, n, label, pos = self.buf, len(self.buf), self.label, self.pos
        unpack = _U32.unpack_from
        unpack_time = _TIME.unpack_from
        start, length, log_all, key = self.start, self.length, self.log_ns, self.key
        # Message records of one writer share one header layout (op, conn, time in a fixed
        # order, 38 bytes): learnt from the first one, checked by its field names on each
        # record, it saves parsing the fields of every message.
        while i < stop:
            fast = self.fast
            if fast is not None and i + fast.size <= n:
                hit = fast.match(buf, i)  # the test below, with one unpack
                if hit is not None:
                    dstart = i + fast.size
                    dend = dstart + hit[2]
                    if dend <= n:
                        start.append(dstart)
                        length.append(hit[2])
                        log_all.append(hit[0])
                        key.append(hit[1])
                        i = dend
                        continue
            if i + 4 > n:
                raise IngestError(f"{label}: chunk at {fmt_offset(pos)}: record cut off at "
                                  f"chunk byte {i:,}")
            (hlen,) = unpack(buf, i)
            hend = i + 4 + hlen
            if hend + 4 > n:
                raise IngestError(f"{label}: chunk at {fmt_offset(pos)}: record header at "
                                  f"chunk byte {i:,} overruns the chunk")
            (dlen,) = unpack(buf, hend)
            dstart = hend + 4
            dend = dstart + dlen
            if dend > n:
                raise IngestError(f"{label}: chunk at {fmt_offset(pos)}: record data at "
                                  f"chunk byte {i:,} overruns the chunk by {dend - n:,} bytes")
            layout = self.layout
            if layout is not None and hlen == MSG_HEADER_LEN:
                b = i + 4
                at_op, at_conn, at_time = layout
                if (buf[b + at_op - 3:b + at_op + 1] == b"op=\x02"
                        and buf[b + at_conn - 5:b + at_conn] == b"conn="
                        and buf[b + at_time - 5:b + at_time] == b"time="):
                    sec, nsec = unpack_time(buf, b + at_time)
                    start.append(dstart)
                    length.append(dlen)
                    log_all.append(sec * _NS + nsec)
                    key.append(unpack(buf, b + at_conn)[0])
                    i = dend
                    continue
            learnt = self._record(i, hend, hlen, dstart, dend)
            i = dend
            if learnt and until_layout:
                break
        return i

    def _record(self, i: int, hend: int, hlen: int, dstart: int, dend: int) -> bool:
        """Return whether the layout was learnt from the record at chunk byte `i`, taken by its
        parsed fields (a message, a connection, another record)."""
        buf, label, pos = self.buf, self.label, self.pos
        fields = parse_fields(buf, i + 4, hend, label, pos)
        op = fields.get("op")
        learnt = False
        if op == b"\x02" and self.layout is None and hlen == MSG_HEADER_LEN:
            self.layout = message_layout(buf, i + 4, hend)
            learnt = True
            try:
                self.fast = None if self.layout is None else MessageRecord(self.layout)
            except ValueError:
                self.fast = None
        if op == b"\x02":
            conn = fields.get("conn")
            t = fields.get("time")
            if conn is None or t is None or len(conn) != 4 or len(t) != 8:
                raise IngestError(f"{label}: chunk at {fmt_offset(pos)}: message "
                                  f"record at chunk byte {i:,} lacks conn or time")
            sec, nsec = _TIME.unpack(t)
            self.start.append(dstart)
            self.length.append(dend - dstart)
            self.log_ns.append(sec * _NS + nsec)
            self.key.append(_U32.unpack(conn)[0])
        elif op == b"\x07":
            self.add_connection(fields, buf[dstart:dend])
        elif op is None:
            raise IngestError(f"{label}: chunk at {fmt_offset(pos)}: record at chunk "
                              f"byte {i:,} has no op field")
        return learnt


def parse_chunk(buf: bytes, pos: int, label: str, add_connection: AddConnection,
                hints: I64 | None = None) -> RawBatch:
    """Return the messages of a decompressed chunk, in record order; add its connections.

    `pos` is the chunk record's place in the file and `label` the file, for errors; `hints`
    the record starts its IndexData records give (see the module's docstring).

    Raises
    ------
    IngestError
        A record is cut off or overruns the chunk, has no op, or a message lacks conn or time.
    """
    if hints is not None and len(hints):
        got = _hinted(buf, pos, label, add_connection, hints)
        if got is not None:
            return got
    w = ChunkWalk(buf, pos, label, add_connection)
    w.walk(0, len(buf))
    return w.batch()


def _hinted(buf: bytes, pos: int, label: str, add_connection: AddConnection, hints: I64
            ) -> RawBatch | None:
    """Return :func:`parse_chunk`'s messages read at the hinted places, or None (walk it all)."""
    n = len(buf)
    w = ChunkWalk(buf, pos, label, add_connection)
    at = w.walk(0, n, until_layout=True)  # up to the message the layout is learnt from
    if w.fast is None or w.layout is None or at >= n:
        return None
    at_op, at_conn, at_time = (4 + x for x in w.layout)
    h = hints[(hints >= at) & (hints <= n - _FAST)]
    if not len(h):
        return None
    head = windows(buf, _FAST)[h]  # (m, 46) copy

    def u32(col: int) -> NDArray[np.int64]:
        return np.ascontiguousarray(head[:, col:col + 4]).view("<u4").ravel().astype(np.int64)

    def named(col: int, name: bytes) -> NDArray[np.bool_]:
        want = np.frombuffer(name, dtype=np.uint8)
        return (head[:, col:col + len(name)] == want).all(axis=1)

    size = u32(4 + MSG_HEADER_LEN)
    end = h + _FAST + size
    ok = ((u32(0) == MSG_HEADER_LEN) & named(at_op - 3, b"op=\x02") & named(at_conn - 5, b"conn=")
          & named(at_time - 5, b"time=") & (end <= n))
    if not ok.all():
        h, head, size, end = h[ok], head[ok], size[ok], end[ok]
        if not len(h):
            return None
    gaps = gaps_between(at, h, end, n)  # None: a hinted message overlaps the next hint
    if gaps is None:
        return None
    first = len(w.start)  # the messages walked before the layout was known come first
    for lo, hi in gaps:
        if w.walk(lo, hi) != hi:
            return None
    walked = w.batch()
    log_ns = u32(at_time) * _NS + u32(at_time + 4)
    both = RawBatch(buf, np.concatenate([walked.start, h + _FAST]),
                    np.concatenate([walked.length, size]),
                    np.concatenate([walked.log_ns, log_ns]),
                    np.concatenate([walked.key, u32(at_conn)]))
    if len(walked) == first:
        return both  # nothing between the hinted messages: in record order already
    return both.take(np.argsort(both.start, kind="stable"))
