"""The records of a ROS 1 bag: header fields, and message records unpacked fast.

:func:`parse_fields` and the ``field_*`` accessors read a record header's ``name=value``
fields, with errors that name the record's byte. Message records of one writer share one header
layout (op, conn, time in a fixed order, 38 bytes); :func:`message_layout` finds it in the
first one and :class:`MessageRecord` then tests and unpacks each record with one
``struct.Struct`` (used by aigtool/ingest/rosbag1.py).
"""

from __future__ import annotations

import struct

from aigtool.errors import IngestError
from aigtool.ingest.log import fmt_offset

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
NS = 1_000_000_000

MSG_HEADER_LEN = 38  # op=<1>, conn=<4>, time=<8>: three fields with their lengths


class MessageRecord:
    """The message records of one learnt header layout, unpacked with one Struct.

    :meth:`match` applies the test of the loop in ``Rosbag1Log._chunk_messages`` (header
    length, the names before the op, conn and time values, op 2) and returns (log time, conn,
    data length), or None.
    """

    def __init__(self, layout: tuple[int, int, int]) -> None:
        at_op, at_conn, at_time = layout
        fields = sorted([(at_op - 3, "op", "3sB", 4), (at_conn - 5, "conn", "5sI", 9),
                         (at_time - 5, "time", "5sII", 13)])
        fmt, pos, index = "<I", 0, 1
        where: dict[str, int] = {}
        for begin, name, code, size in fields:
            if begin < pos:
                raise ValueError("overlapping header fields")
            fmt += f"{begin - pos}x{code}" if begin > pos else code
            where[name] = index
            index += len(code) - 1
            pos = begin + size
        fmt += f"{MSG_HEADER_LEN - pos}xI" if pos < MSG_HEADER_LEN else "I"
        self._struct = struct.Struct(fmt)
        self.size = self._struct.size
        self._op, self._conn, self._time = where["op"], where["conn"], where["time"]

    def match(self, buf: bytes, i: int) -> tuple[int, int, int] | None:
        v = self._struct.unpack_from(buf, i)
        op, conn, tm = self._op, self._conn, self._time
        if (v[0] != MSG_HEADER_LEN or v[op] != b"op=" or v[op + 1] != 2
                or v[conn] != b"conn=" or v[tm] != b"time="):
            return None
        return v[tm + 1] * NS + v[tm + 2], v[conn + 1], v[-1]


def message_layout(buf: bytes, start: int, end: int) -> tuple[int, int, int] | None:
    """Return the offsets (from `start`) of the op, conn and time values of a message header."""
    found: dict[bytes, int] = {}
    pos = start
    while pos + 4 <= end:
        (k,) = _U32.unpack_from(buf, pos)
        item = buf[pos + 4:pos + 4 + k]
        eq = item.find(b"=")
        found[item[:eq]] = pos + 4 + eq + 1 - start
        pos += 4 + k
    try:
        return found[b"op"], found[b"conn"], found[b"time"]
    except KeyError:
        return None


def parse_fields(buf: bytes, start: int, end: int, label: str, where: int) -> dict[str, bytes]:
    """Return the ``name=value`` fields of a record header in ``buf[start:end]``.

    Parameters
    ----------
    buf : bytes
        Holds the header.
    start, end : int
        The header bytes (after its 4-byte length).
    label : str
        How errors name the file.
    where : int
        File offset of the record, for error messages.
    """
    fields: dict[str, bytes] = {}
    pos = start
    while pos < end:
        if pos + 4 > end:
            raise IngestError(f"{label}: {fmt_offset(where)}: record header field length cut "
                              "off")
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + n > end:
            raise IngestError(f"{label}: {fmt_offset(where)}: record header field of {n:,} "
                              f"bytes overruns the header ({end - pos:,} left)")
        item = buf[pos:pos + n]
        pos += n
        eq = item.find(b"=")
        if eq < 0:
            raise IngestError(f"{label}: {fmt_offset(where)}: record header field without "
                              f"'=': {item[:40]!r}")
        fields[item[:eq].decode("latin-1")] = item[eq + 1:]
    return fields


def field_bytes(fields: dict[str, bytes], name: str, size: int, label: str, where: int) -> bytes:
    """Return the value of header field `name`, which must be `size` bytes long."""
    v = fields.get(name)
    if v is None or len(v) != size:
        found = "missing" if v is None else f"{len(v)} bytes"
        raise IngestError(f"{label}: {fmt_offset(where)}: record header field {name!r}: "
                          f"expected {size} bytes, found {found}")
    return v


def field_u32(fields: dict[str, bytes], name: str, label: str, where: int) -> int:
    """Return header field `name` as a little-endian uint32."""
    return int(_U32.unpack(field_bytes(fields, name, 4, label, where))[0])


def field_u64(fields: dict[str, bytes], name: str, label: str, where: int) -> int:
    """Return header field `name` as a little-endian uint64."""
    return int(struct.unpack("<Q", field_bytes(fields, name, 8, label, where))[0])


def field_time(fields: dict[str, bytes], name: str, label: str, where: int) -> int:
    """Return header field `name`, a ROS time (sec, nsec), in ns."""
    sec, nsec = _TIME.unpack(field_bytes(fields, name, 8, label, where))
    return sec * NS + nsec


def field_op(fields: dict[str, bytes], label: str, where: int) -> int:
    """Return the record's op code."""
    return field_bytes(fields, "op", 1, label, where)[0]
