"""Damaged logs: cut, flipped, repeated chunks; read up to the damage, report it, or refuse it.

docs/formats.md, "Damaged logs". The hypothesis test at the end damages a small simulated log
at random and requires no traceback, a named place in any error, and every message of the
chunks before the damage.
"""

from __future__ import annotations

import re
import shutil
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, IndexType, Writer
from synthetic import synthetic_records

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import decompress_chunk, strict_reading
from aigtool.ingest.mcap_records import OP_CHUNK, OP_FOOTER
from aigtool.ingest.mcapfile import McapLog
from aigtool.ingest.ros.encode import encode_records, ros2_definition
from aigtool.ingest.rosbag1 import Rosbag1Log
from aigtool.ingest.rosbag2 import Rosbag2Log
from aigtool.ingest.writers import write_log
from aigtool.report.provenance import sha256_file

PLACE = re.compile(r"byte [\d,]+|first bytes|index_pos")


def _mcap_bytes(seconds: float = 0.5, *, index: bool = True, chunk_size: int = 2048,
                compression: CompressionType = CompressionType.ZSTD) -> bytes:
    import io

    f = io.BytesIO()
    w = Writer(f, chunk_size=chunk_size, compression=compression,
               index_types=IndexType.ALL if index else IndexType.NONE,
               repeat_channels=index, repeat_schemas=index, use_chunking=True,
               use_statistics=index, use_summary_offsets=index)
    w.start(profile="ros2", library="test")
    schemas: dict[str, int] = {}
    chans: dict[str, int] = {}
    seq = 0
    for m in encode_records(synthetic_records(seconds), Config(), cdr=True):
        if m.topic not in chans:
            if m.msgtype not in schemas:
                text, _ = ros2_definition(m.msgtype)
                schemas[m.msgtype] = w.register_schema(m.msgtype, "ros2msg", text.encode())
            chans[m.topic] = w.register_channel(m.topic, "cdr", schemas[m.msgtype])
        w.add_message(chans[m.topic], log_time=m.t_ns, data=m.data, publish_time=m.t_ns,
                      sequence=seq)
        seq += 1
    w.finish()
    return f.getvalue()


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, end) of every Chunk record, by walking the records."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == OP_FOOTER:
            break
        if op == OP_CHUNK:
            out.append((pos, pos + 9 + length))
        pos += 9 + length
    return out


def _messages(p: Path) -> tuple[list[tuple[int, int, bytes]], McapLog]:
    log = McapLog(p, Config())
    return list(log.container.messages()), log


# ---------------------------------------------------------------- item 5: cut files

@pytest.mark.parametrize("index", [True, False])
def test_cut_mcap_keeps_every_complete_chunk(tmp_path: Path, index: bool) -> None:
    data = _mcap_bytes(index=index)
    p = tmp_path / "x.mcap"
    p.write_bytes(data)
    whole, _ = _messages(p)
    chunks = _chunks(data)
    assert len(chunks) >= 4
    # the last byte, exactly at a chunk boundary, inside a chunk
    for cut in (len(data) - 1, chunks[2][0], (chunks[2][0] + chunks[2][1]) // 2):
        p.write_bytes(data[:cut])
        with strict_reading(), pytest.raises(IngestError, match=PLACE):
            list(McapLog(p, Config()).records())
        got, log = _messages(p)
        assert got == whole[:len(got)]
        if cut < len(data) - 1:
            assert len(got) == sum(len(_chunk_messages(data, *c)) for c in chunks[:2])
            assert log.defects.bytes_skipped == len(data[:cut]) - chunks[2][0]
        assert any(("truncated" in n or "closing MCAP magic" in n) and "byte" in n
                   for n in log.defects.notes), log.defects.notes
        if chunks[2][0] < cut < chunks[2][1]:
            assert any("log time" in n and "lost" in n for n in log.defects.notes)


# ---------------------------------------------------------------- item 6: repeated chunks

@pytest.mark.parametrize("index", [True, False])
def test_repeated_chunk_is_read_once_and_reported(tmp_path: Path, index: bool) -> None:
    data = _mcap_bytes(index=index)
    p = tmp_path / "x.mcap"
    p.write_bytes(data)
    whole, _ = _messages(p)
    start, end = _chunks(data)[1]
    p.write_bytes(data[:end] + data[start:end] + data[end:])
    got, log = _messages(p)
    assert got == whole
    assert any(f"chunk at byte {end:,} repeats the one at byte {start:,}" in n
               for n in log.defects.notes), log.defects.notes
    with strict_reading(), pytest.raises(IngestError, match=f"byte {end:,} repeats"):
        list(McapLog(p, Config()).records())


def test_repeated_loose_message_is_read_once(tmp_path: Path) -> None:
    def rec(op: int, body: bytes) -> bytes:
        return struct.pack("<BQ", op, len(body)) + body

    def string(s: str) -> bytes:
        return struct.pack("<I", len(s)) + s.encode()

    header = rec(1, string("ros2") + string("t"))
    channel = rec(4, struct.pack("<HH", 1, 0) + string("/x") + string("cdr")
                  + struct.pack("<I", 0))
    msg = rec(5, struct.pack("<HIQQ", 1, 3, 5, 5) + b"abcd")
    other = rec(5, struct.pack("<HIQQ", 1, 4, 5, 5) + b"abcd")  # next sequence: kept
    footer = rec(2, struct.pack("<QQI", 0, 0, 0))
    p = tmp_path / "x.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + header + channel + msg + msg + other + footer
                  + b"\x89MCAP0\r\n")
    got, log = _messages(p)
    assert len(got) == 2
    assert any("Message at byte" in n and "repeats" in n for n in log.defects.notes)


# ---------------------------------------------------------------- item 7: no metadata.yaml

def test_bag_folder_without_metadata_hashes_its_storage_files(tmp_path: Path) -> None:
    bag = write_log(synthetic_records(0.3), tmp_path / "b", "ros2", cfg=Config())
    (bag / "metadata.yaml").unlink()
    first = sha256_file(bag)
    copy = tmp_path / "c"
    shutil.copytree(bag, copy)
    assert sha256_file(copy) == first
    storage = next(copy.glob("*.mcap"))
    storage.write_bytes(storage.read_bytes() + b"\0")
    assert sha256_file(copy) != first
    empty = tmp_path / "e"
    empty.mkdir()
    with pytest.raises(IngestError, match="without metadata.yaml or storage files"):
        sha256_file(empty)


# ---------------------------------------------------------------- item 11: writers' CRCs

def test_ros2_writer_writes_chunk_crcs_and_a_flip_is_found(tmp_path: Path) -> None:
    bag = write_log(synthetic_records(0.5), tmp_path / "b", "ros2", cfg=Config())
    storage = next(bag.glob("*.mcap"))
    data = storage.read_bytes()
    chunks = _chunks(data)
    assert chunks
    for pos, end in chunks:
        _, _, size, crc, clen = struct.unpack_from("<QQQII", data, pos + 9)
        comp = data[pos + 9 + 32:pos + 9 + 32 + clen].decode()
        start = pos + 9 + 32 + clen + 8
        records = decompress_chunk("x", pos, comp, data[start:end], size, raw="",
                                   codecs=("zstd", "lz4"))
        assert crc == zlib.crc32(records) != 0
    # A flipped byte inside the compressed records is found: refused, or skipped and reported
    pos, end = chunks[0]
    bad = bytearray(data)
    bad[(pos + end) // 2] ^= 0x04
    storage.write_bytes(bytes(bad))
    with strict_reading(), pytest.raises(IngestError, match=r"chunk at byte [\d,]+"):
        list(Rosbag2Log(bag, Config()).records())
    log = Rosbag2Log(bag, Config())
    list(log.records())
    assert log.defects.bytes_skipped > 0


# ---------------------------------------------------------------- fuzz: cut, flip, repeat

_SMALL = _mcap_bytes(0.4)
_SMALL_CHUNKS = _chunks(_SMALL)


def _read(blob: bytes, tmp: Path) -> tuple[list[tuple[int, int, bytes]], McapLog] | None:
    p = tmp / "fuzz.mcap"
    p.write_bytes(blob)
    try:
        got, log = _messages(p)
        list(log.records())
    except IngestError as exc:
        assert PLACE.search(str(exc)), str(exc)
        assert "\n" not in str(exc)
        return None
    return got, log


@settings(deadline=None, max_examples=80,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_damaged_small_log_keeps_what_precedes_the_damage(tmp_path: Path,
                                                          data: st.DataObject) -> None:
    whole, _ = _messages_of(tmp_path)
    kind = data.draw(st.sampled_from(["cut", "flip", "repeat"]))
    blob = _SMALL
    if kind == "cut":
        at = data.draw(st.integers(0, len(blob) - 1))
        blob = blob[:at]
    elif kind == "flip":
        at = data.draw(st.integers(0, len(blob) - 1))
        bit = data.draw(st.integers(0, 7))
        b = bytearray(blob)
        b[at] ^= 1 << bit
        blob = bytes(b)
    else:
        i = data.draw(st.integers(0, len(_SMALL_CHUNKS) - 1))
        start, at = _SMALL_CHUNKS[i]
        blob = blob[:at] + blob[start:at] + blob[at:]
    out = _read(blob, tmp_path)
    if kind == "repeat":
        assert out is not None and out[0] == whole
        return
    if out is None:
        return
    got, _ = out
    data_end = _SMALL_CHUNKS[-1][1]
    if kind == "cut" or at < data_end:
        # every message of the chunks that end before the damage is kept
        before = [m for s, e in _SMALL_CHUNKS if e <= at
                  for m in _chunk_messages(_SMALL, s, e)]
        kept = set(got)
        assert all(m in kept for m in before)


def _messages_of(tmp: Path) -> tuple[list[tuple[int, int, bytes]], McapLog]:
    p = tmp / "whole.mcap"
    p.write_bytes(_SMALL)
    return _messages(p)


def _chunk_messages(data: bytes, start: int, end: int) -> list[tuple[int, int, bytes]]:
    from aigtool.ingest.mcapfile import McapContainer

    c = McapContainer(data, "small")
    return c._parse_chunk(*c._chunk_body(data[start + 9:end], start))


def test_cut_ros1_bag_fuzz(tmp_path: Path) -> None:
    src = write_log(synthetic_records(0.5), tmp_path / "x.bag", "ros1", cfg=Config())
    data = src.read_bytes()
    whole = list(Rosbag1Log(src, Config())._raw())
    p = tmp_path / "cut.bag"
    for cut in range(100, len(data), max(1, len(data) // 40)):
        p.write_bytes(data[:cut])
        try:
            log = Rosbag1Log(p, Config())
            got = list(log._raw())
        except IngestError as exc:
            assert PLACE.search(str(exc)), str(exc)
            continue
        assert got == whole[:len(got)]
