"""The records of one decompressed MCAP chunk, as a :class:`~aigtool.ingest.rawbatch.RawBatch`.

:func:`parse_chunk` walks the chunk's records from its first byte to its last, as the format
defines them (each record's length gives the next one's place). The walk is a Python loop, one
step per record; an indexed file tells where each message of a chunk starts (its MessageIndex
records, read with the chunk), so that the messages there are checked and read as arrays and
only what lies between them (the Schema and Channel records) is walked. The places from the
index are hints only: every field comes from the chunk's own bytes, and a hint that does not
hold there (another record, a place inside a message, a message that overlaps the next) is
left to the walk, whose result (messages, errors, the schemas and channels learnt) is the one
of the walk from the first byte (docs/performance.md, "Reading: messages as offsets").
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from aigtool.errors import IngestError
from aigtool.ingest.log import fmt_offset
from aigtool.ingest.mcap_records import OP_CHANNEL, OP_MESSAGE, OP_SCHEMA
from aigtool.ingest.rawbatch import RawBatch, gaps_between, windows

I64 = NDArray[np.int64]

_OPLEN = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")  # op, length, then the Message fields before data
_HEAD = _MESSAGE_RECORD.size  # 31: a Message record's bytes before its data
_OP_MESSAGE_INDEX = 0x07
_INDEX_HEAD = struct.Struct("<BQHI")  # op, length, channel id, records length

Learn = Callable[[int, bytes, int], None]
"""``learn(op, body, offset)``: take a Schema or Channel record found in a chunk."""


def message_index_starts(data: bytes) -> I64 | None:
    """Return the chunk offsets the MessageIndex records in `data` give, sorted, unique.

    None when `data` is not a run of whole MessageIndex records (no hints then).
    """
    pos, n = 0, len(data)
    parts = []
    while pos < n:
        if pos + _INDEX_HEAD.size > n:
            return None
        op, length, _cid, size = _INDEX_HEAD.unpack_from(data, pos)
        end = pos + 9 + length
        if op != _OP_MESSAGE_INDEX or end > n or size % 16 or 15 + size > length + 9:
            return None
        pairs = np.frombuffer(data, dtype="<u8", count=size // 8, offset=pos + 15)
        parts.append(pairs[1::2])
        pos = end
    if not parts:
        return None
    starts = np.sort(np.concatenate(parts))
    if len(starts) and int(starts[-1]) >= 1 << 62:
        return None
    starts = starts.astype(np.int64)
    return starts[np.r_[True, starts[1:] != starts[:-1]]] if len(starts) else starts


def parse_chunk(records: bytes, offset: int, label: str, learn: Learn,
                hints: I64 | None = None) -> RawBatch:
    """Return the messages of a decompressed chunk, in record order; learn its other records.

    `offset` is the chunk's place in the file and `label` the file, for errors; `hints` the
    message starts its MessageIndex records give (see the module's docstring).

    Raises
    ------
    IngestError
        A record is cut off or overruns the chunk, or a Message record is too short.
    """
    if hints is not None and len(hints):
        got = _hinted(records, hints, offset, label, learn)
        if got is not None:
            return got
    cols = _Cols()
    _walk(records, 0, len(records), offset, label, learn, cols)
    return cols.batch(records, offset, label)


class _Cols:
    """The message columns a walk collects."""

    def __init__(self) -> None:
        self.start: list[int] = []
        self.length: list[int] = []
        self.log_ns: list[int] = []
        self.key: list[int] = []

    def batch(self, buf: bytes, offset: int, label: str) -> RawBatch:
        """Return the columns as a batch over `buf` (raises IngestError: a time past int64)."""
        try:
            log_ns = np.array(self.log_ns, dtype=np.int64)
        except OverflowError:
            i = next(i for i, t in enumerate(self.log_ns) if t >= 1 << 63)
            raise IngestError(f"{label}: chunk at {fmt_offset(offset)}: message at chunk byte "
                              f"{self.start[i] - _HEAD:,} has log time {self.log_ns[i]} ns, "
                              "past int64") from None
        return RawBatch(buf, np.array(self.start, dtype=np.int64),
                        np.array(self.length, dtype=np.int64), log_ns,
                        np.array(self.key, dtype=np.int64))


def _walk(records: bytes, pos: int, stop: int, offset: int, label: str, learn: Learn,
          cols: _Cols) -> int:
    """Walk the records from chunk byte `pos` until `stop` is reached or passed; return where.

    Bounds are those of the whole chunk (a record may run past `stop`: the caller sees it in
    the place returned).
    """
    n = len(records)
    start, length, log_all, key = cols.start, cols.length, cols.log_ns, cols.key
    unpack_oplen, unpack_msg = _OPLEN.unpack_from, _MSG.unpack_from
    unpack_message = _MESSAGE_RECORD.unpack_from
    last = n - _HEAD
    while pos < stop:
        if pos <= last:
            # the usual record, a whole Message: one unpack
            op, size, cid, _seq, log_ns, _pub = unpack_message(records, pos)
            end = pos + 9 + size
            if op == OP_MESSAGE and size >= 22 and end <= n:
                start.append(pos + _HEAD)
                length.append(size - 22)
                log_all.append(log_ns)
                key.append(cid)
                pos = end
                continue
        if pos + 9 > n:
            raise IngestError(f"{label}: chunk at {fmt_offset(offset)}: record header "
                              f"cut off at chunk byte {pos:,}")
        op, size = unpack_oplen(records, pos)
        body = pos + 9
        end = body + size
        if end > n:
            raise IngestError(f"{label}: chunk at {fmt_offset(offset)}: record (op "
                              f"{op}) at chunk byte {pos:,} overruns the chunk by "
                              f"{end - n:,} bytes")
        if op == OP_MESSAGE:
            if size < 22:
                raise IngestError(f"{label}: chunk at {fmt_offset(offset)}: Message "
                                  f"record at chunk byte {pos:,} is {size} bytes long")
            cid, _seq, log_ns, _pub = unpack_msg(records, body)
            start.append(body + 22)
            length.append(size - 22)
            log_all.append(log_ns)
            key.append(cid)
        elif op in (OP_SCHEMA, OP_CHANNEL):
            learn(op, records[body:end], offset)
        pos = end
    return pos


def _hinted(records: bytes, hints: I64, offset: int, label: str, learn: Learn
            ) -> RawBatch | None:
    """Return :func:`parse_chunk`'s messages read at the hinted places, or None (walk it all)."""
    n = len(records)
    h = hints[(hints >= 0) & (hints <= n - _HEAD)]
    if not len(h):
        return None
    head = windows(records, _HEAD)[h]  # (m, 31) copy
    size = np.ascontiguousarray(head[:, 1:9]).view("<u8").ravel()
    ok = (head[:, 0] == OP_MESSAGE) & (size >= 22) & (size <= n)
    end = h + 9 + np.where(ok, size, 0).astype(np.int64)
    ok &= end <= n
    if not ok.all():
        h, head, size, end = h[ok], head[ok], size[ok], end[ok]
        if not len(h):
            return None
    gaps = gaps_between(0, h, end, n)  # None: a hinted message overlaps the next hint
    if gaps is None:
        return None
    cols = _Cols()
    for lo, hi in gaps:
        if _walk(records, lo, hi, offset, label, learn, cols) != hi:
            return None
    start = h + _HEAD
    length = size.astype(np.int64) - 22
    log_ns = np.ascontiguousarray(head[:, 15:23]).view("<u8").ravel()
    cid = np.ascontiguousarray(head[:, 9:11]).view("<u2").ravel().astype(np.int64)
    if bool((log_ns >= 1 << 63).any()):
        return None  # a log time past int64: the walk gives it as it is
    if not cols.start:
        return RawBatch(records, start, length, log_ns.astype(np.int64), cid)
    walked = cols.batch(records, offset, label)
    both = RawBatch(records, np.concatenate([start, walked.start]),
                    np.concatenate([length, walked.length]),
                    np.concatenate([log_ns.astype(np.int64), walked.log_ns]),
                    np.concatenate([cid, walked.key]))
    return both.take(np.argsort(both.start, kind="stable"))
