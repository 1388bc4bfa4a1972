"""The MCAP record layer: magic, opcodes, a checked cursor over a record body, Schema, Channel.

The layer under the MCAP reader (:mod:`aigtool.ingest.mcapfile`), whose container reads the mcap
storage of rosbag2 too.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from aigtool.errors import IngestError
from aigtool.ingest.log import fmt_offset

MCAP_MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL = 0x01, 0x02, 0x03, 0x04
OP_MESSAGE, OP_CHUNK = 0x05, 0x06
OP_DATA_END = 0x0F

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")

RawMessage = tuple[int, int, bytes]  # (log time ns, channel id, data)


@dataclass
class Schema:
    """An MCAP schema: the message type and its definition."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    """An MCAP channel: a topic with its message encoding and schema."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str] = field(default_factory=dict)


class RecordBody:
    """A cursor over one record body that reports overruns with the file offset."""

    __slots__ = ("buf", "pos", "base", "label")

    def __init__(self, buf: bytes, base: int, label: str) -> None:
        self.buf, self.pos, self.base, self.label = buf, 0, base, label

    def _need(self, n: int, what: str) -> None:
        if self.pos + n > len(self.buf):
            raise IngestError(f"{self.label}: {fmt_offset(self.base + self.pos)}: record too "
                              f"short for {what} (needs {n} bytes, {len(self.buf) - self.pos} "
                              "left)")

    def u16(self, what: str) -> int:
        self._need(2, what)
        (v,) = _U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return v

    def u32(self, what: str) -> int:
        self._need(4, what)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def u64(self, what: str) -> int:
        self._need(8, what)
        (v,) = _U64.unpack_from(self.buf, self.pos)
        self.pos += 8
        return v

    def blob(self, n: int, what: str) -> bytes:
        self._need(n, what)
        v = self.buf[self.pos:self.pos + n]
        self.pos += n
        return v

    def string(self, what: str) -> str:
        n = self.u32(what)
        return self.blob(n, what).decode("utf-8", "replace")


def parse_schema(body: RecordBody) -> Schema:
    """Return the Schema record at the cursor."""
    sid = body.u16("schema id")
    name = body.string("schema name")
    encoding = body.string("schema encoding")
    data = body.blob(body.u32("schema data length"), "schema data")
    return Schema(sid, name, encoding, data)


def parse_channel(body: RecordBody) -> Channel:
    """Return the Channel record at the cursor."""
    cid = body.u16("channel id")
    schema_id = body.u16("channel schema id")
    topic = body.string("channel topic")
    encoding = body.string("channel message encoding")
    size = body.u32("channel metadata length")
    end = body.pos + size
    meta: dict[str, str] = {}
    while body.pos < end:
        key = body.string("channel metadata key")
        meta[key] = body.string("channel metadata value")
    return Channel(cid, schema_id, topic, encoding, meta)
