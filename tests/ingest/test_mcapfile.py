"""MCAP reader: every layout the mcap writer makes, log-time order, and broken files."""

from __future__ import annotations

import io
import random
import struct
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import CompressionType, IndexType, Writer
from synthetic import synthetic_records

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import strict_reading
from aigtool.ingest.mcap_records import MCAP_MAGIC
from aigtool.ingest.mcapfile import McapLog
from aigtool.ingest.ros.encode import Outgoing, encode_records, ros1_definition, ros2_definition
from aigtool.ingest.ros.names import ros1_msgtype


def _messages(seconds: float = 1.0, *, cdr: bool = True) -> list[Outgoing]:
    return list(encode_records(synthetic_records(seconds), Config(), cdr=cdr))


def write_mcap(path: Path, msgs: list[Outgoing], *, chunked: bool = True,
               compression: CompressionType = CompressionType.ZSTD,
               index: bool = True, chunk_size: int = 4096, ros1: bool = False) -> Path:
    """Write `msgs` with the official mcap writer in the layout asked for."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression,
                   index_types=IndexType.ALL if index else IndexType.NONE,
                   repeat_channels=index, repeat_schemas=index, use_chunking=chunked,
                   use_statistics=index, use_summary_offsets=index)
        w.start(profile="ros1" if ros1 else "ros2", library="test")
        schemas: dict[str, int] = {}
        chans: dict[str, int] = {}
        for m in msgs:
            if m.topic not in chans:
                if m.msgtype not in schemas:
                    if ros1:
                        text, _ = ros1_definition(m.msgtype)
                        schemas[m.msgtype] = w.register_schema(ros1_msgtype(m.msgtype),
                                                               "ros1msg", text.encode())
                    else:
                        text, _ = ros2_definition(m.msgtype)
                        schemas[m.msgtype] = w.register_schema(m.msgtype, "ros2msg",
                                                               text.encode())
                chans[m.topic] = w.register_channel(m.topic, "ros1" if ros1 else "cdr",
                                                    schemas[m.msgtype])
            w.add_message(chans[m.topic], log_time=m.t_ns, data=m.data, publish_time=m.t_ns)
        w.finish()
    return path


def library_messages(path: Path) -> list[tuple[int, str, bytes]]:
    """The messages as the mcap library reads them, in log-time order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(m.log_time, c.topic, bytes(m.data))
                for _s, c, m in make_reader(f).iter_messages(log_time_order=True)]


def our_messages(log: McapLog) -> list[tuple[int, str, bytes]]:
    topic = {c.key: c.topic for c in log.connections}
    return [(t, topic[k], bytes(d)) for t, k, d in log._raw()]


LAYOUTS: dict[str, dict[str, Any]] = {
    "zstd": {},
    "lz4": {"compression": CompressionType.LZ4},
    "uncompressed": {"compression": CompressionType.NONE},
    "unchunked": {"chunked": False},
    "noindex": {"index": False},
    "noindex-unchunked": {"index": False, "chunked": False},
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_layout_reads_like_the_mcap_library(tmp_path: Path, layout: str) -> None:
    msgs = _messages(1.0)
    p = write_mcap(tmp_path / "x.mcap", msgs, **LAYOUTS[layout])
    log = McapLog(p, Config())
    ours = our_messages(log)
    assert ours == library_messages(p)
    assert log.message_count == len(msgs)
    assert (log.start_ns, log.end_ns) == (msgs[0].t_ns, msgs[-1].t_ns)
    assert sum(t.count for t in log.topics) == len(msgs)
    assert ("indexed" in log.detail) == (LAYOUTS[layout].get("index", True)
                                         and LAYOUTS[layout].get("chunked", True))
    recs = list(log.records())
    expected = [r for r in synthetic_records(1.0) if type(r).__name__ != "ScanRequest"]
    assert len(recs) == len(expected)
    assert [r.t_ns for r in recs] == sorted(r.t_ns for r in recs)


def test_ros1_profile(tmp_path: Path) -> None:
    msgs = _messages(0.5, cdr=False)
    p = write_mcap(tmp_path / "x.mcap", msgs, ros1=True)
    log = McapLog(p, Config())
    assert log.ros_version == 1
    assert {t.encoding for t in log.topics} == {"ros1"}
    expected = [r for r in synthetic_records(0.5) if type(r).__name__ != "ScanRequest"]
    assert len(list(log.records())) == len(expected)


@pytest.mark.parametrize("index", [True, False])
def test_out_of_order_messages_come_out_in_log_time_order(tmp_path: Path, index: bool) -> None:
    msgs = _messages(1.0)
    rnd = random.Random(4)
    shuffled = msgs[:]
    rnd.shuffle(shuffled)
    # Small chunks: their time ranges overlap, so the reader has to merge them.
    p = write_mcap(tmp_path / "x.mcap", shuffled, index=index, chunk_size=2048)
    log = McapLog(p, Config())
    ours = our_messages(log)
    times = [t for t, _, _ in ours]
    assert times == sorted(times)
    assert sorted(ours) == sorted(library_messages(p))


def test_empty_file_with_no_messages(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "x.mcap", [])
    log = McapLog(p, Config())
    assert (log.message_count, log.start_ns, log.end_ns, log.topics) == (0, None, None, [])
    assert list(log.records()) == []


def test_talker_fixture_all_messages(tmp_path: Path) -> None:
    p = Path(__file__).resolve().parents[1] / "data" / "rosbag2_talker_mcap" / "talker.mcap"
    log = McapLog(p, Config())
    assert log.message_count == 20
    assert sum(1 for _ in log.message_times()) == 20
    assert {t.name: t.count for t in log.topics} == {"/topic": 10, "/rosout": 10,
                                                     "/parameter_events": 0}


# ---------------------------------------------------------------- broken files

def _read_all(p: Path) -> int:
    log = McapLog(p, Config())
    n = sum(1 for _ in log.message_times())
    return n + sum(1 for _ in log.records())


def test_not_mcap(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"\x89MCAQ0\r\n" + bytes(100))
    with pytest.raises(IngestError, match=r"x\.mcap: not an MCAP file \(first bytes 89 4d"):
        McapLog(p, Config())


def test_truncated_unindexed_file_names_the_offset(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "x.mcap", _messages(0.5), index=False)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with strict_reading(), pytest.raises(
            IngestError, match=r"x\.mcap: byte [\d,]+: record \(op \d+\) of [\d,]+ "
                               r"bytes runs past the end of the file .*truncated"):
        _read_all(p)
    # Without --strict: every complete record before the cut, and the loss reported.
    log = McapLog(p, Config())
    assert 0 < log.message_count < len(_messages(0.5))
    assert log.defects.bytes_skipped > 0
    assert any("runs past the end of the file" in n and "bytes skipped" in n
               for n in log.defects.notes)
    assert sum(1 for _ in log.records()) > 0


def _chunk_offset(p: Path) -> int:
    from mcap.reader import make_reader

    with open(p, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return int(summary.chunk_indexes[0].chunk_start_offset)


def test_crc_mismatch(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "x.mcap", _messages(0.5), compression=CompressionType.NONE)
    data = bytearray(p.read_bytes())
    off = _chunk_offset(p)
    data[off + 200] ^= 0x55  # inside the chunk's uncompressed records
    p.write_bytes(bytes(data))
    with strict_reading(), pytest.raises(IngestError,
                                         match=r"chunk at byte [\d,]+: CRC mismatch \(stored 0x"):
        _read_all(p)
    # Without --strict: that chunk skipped and reported, the others read.
    log = McapLog(p, Config())
    got = [t for _, t in log.message_times()]
    assert 0 < len(got) < len(_messages(0.5))
    assert log.defects.crc_errors == 1
    assert any("CRC mismatch" in n and "log time" in n for n in log.defects.notes)


def test_bad_zstd_data(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "x.mcap", _messages(0.5))
    data = bytearray(p.read_bytes())
    off = _chunk_offset(p)
    # Opcode, length, 3 x u64, crc, compression "zstd" (4 + 4 bytes), records length: data.
    start = off + 9 + 8 * 3 + 4 + 8 + 8
    assert data[start:start + 4] == b"\x28\xb5\x2f\xfd"
    for i in range(start + 10, start + 40):
        data[i] ^= 0xFF
    p.write_bytes(bytes(data))
    with strict_reading(), pytest.raises(
            IngestError, match=r"chunk at byte [\d,]+: (bad zstd data|CRC mismatch|"
                               r"decompressed to)"):
        _read_all(p)
    log = McapLog(p, Config())
    assert 0 < sum(1 for _ in log.message_times()) < len(_messages(0.5))
    assert log.defects.bytes_skipped > 0


def test_unknown_compression(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "x.mcap", _messages(0.2), compression=CompressionType.LZ4)
    data = p.read_bytes()
    off = _chunk_offset(p)
    pos = off + 9 + 8 * 3 + 4 + 4
    assert data[pos:pos + 3] == b"lz4"
    p.write_bytes(data[:pos] + b"xz4" + data[pos + 3:])
    with strict_reading(), pytest.raises(IngestError, match=r"unsupported compression 'xz4'"):
        _read_all(p)
    log = McapLog(p, Config())
    assert sum(1 for _ in log.records()) >= 0
    assert any("unsupported compression 'xz4'" in n for n in log.defects.notes)


def test_chunk_index_past_the_end(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    p = write_mcap(tmp_path / "x.mcap", _messages(0.2))
    with open(p, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[0]
    data = bytearray(p.read_bytes())
    # Find the ChunkIndex record (op 0x08) and make its chunk length huge.
    needle = struct.pack("<QQQQ", ci.message_start_time, ci.message_end_time,
                         ci.chunk_start_offset, ci.chunk_length)
    at = data.rfind(needle)
    assert at > 0
    struct.pack_into("<Q", data, at + 24, 10**9)
    p.write_bytes(bytes(data))
    with pytest.raises(IngestError, match="past the end of the file"):
        McapLog(p, Config())


def test_message_on_an_undefined_channel(tmp_path: Path) -> None:
    # Magic, header, then a loose Message on channel 7, which no Channel record defines.
    def rec(op: int, body: bytes) -> bytes:
        return struct.pack("<BQ", op, len(body)) + body

    header = rec(1, struct.pack("<I", 4) + b"ros2" + struct.pack("<I", 1) + b"t")
    msg = rec(5, struct.pack("<HIQQ", 7, 0, 5, 5) + b"abc")
    footer = rec(2, struct.pack("<QQI", 0, 0, 0))
    p = tmp_path / "x.mcap"
    p.write_bytes(MCAP_MAGIC + header + msg + footer + MCAP_MAGIC)
    with strict_reading(), pytest.raises(IngestError,
                                         match="message on channel 7, which no Channel record"):
        McapLog(p, Config())
    log = McapLog(p, Config())
    assert log.message_count == 0
    assert any("message on channel 7" in n for n in log.defects.notes)


def _fuzz_cases(data: bytes, n: int, seed: int) -> list[tuple[str, bytes]]:
    rnd = random.Random(seed)
    size = len(data)
    cuts = sorted({*range(0, 64, 3), *rnd.sample(range(size), min(n, size)),
                   *range(max(0, size - 120), size, 4)})
    cases = [(f"cut {c}", data[:c]) for c in cuts]
    for off in sorted(rnd.sample(range(size), min(n, size))):
        b = bytearray(data)
        b[off] ^= 1 << rnd.randrange(8)
        cases.append((f"flip {off}", bytes(b)))
    return cases


def fuzz_reader(tmp_path: Path, data: bytes, opener: Any, n: int = 60, seed: int = 0) -> int:
    """Open and read every broken copy: each must read or raise IngestError; return errors."""
    p = tmp_path / "fuzz.bin"
    errors = 0
    for what, blob in _fuzz_cases(data, n, seed):
        p.write_bytes(blob)
        try:
            log = opener(p)
            sum(1 for _ in log.message_times())
            sum(1 for _ in log.records())
            log.close()
        except IngestError as exc:
            assert "\n" not in str(exc), what
            assert str(p) in str(exc), (what, str(exc))
            errors += 1
        except Exception as exc:  # pragma: no cover - the assertion reports it
            raise AssertionError(f"{what}: {type(exc).__name__}: {exc}") from exc
    return errors


@pytest.mark.parametrize("layout", ["zstd", "lz4", "uncompressed", "noindex"])
def test_truncated_or_flipped_files_read_or_raise_ingest_error(tmp_path: Path,
                                                               layout: str) -> None:
    msgs = _messages(0.3)
    p = write_mcap(tmp_path / "x.mcap", msgs, **LAYOUTS[layout])
    errors = fuzz_reader(tmp_path, p.read_bytes(), lambda q: McapLog(q, Config()))
    assert errors > 0  # the fuzzing did break files


def test_fuzz_helper_catches_other_exceptions(tmp_path: Path) -> None:
    def bad(_p: Path) -> Any:
        raise KeyError("boom")

    with pytest.raises(AssertionError, match="KeyError"):
        fuzz_reader(tmp_path, b"x" * 10, bad, n=2)


def test_reads_from_memory_like_a_file(tmp_path: Path) -> None:
    from aigtool.ingest.mcapfile import McapContainer

    p = write_mcap(tmp_path / "x.mcap", _messages(0.2))
    a = McapContainer(p, "a")
    b = McapContainer(p.read_bytes(), "b")
    assert list(a.messages()) == list(b.messages())
    assert io.BytesIO(p.read_bytes()).read(8) == MCAP_MAGIC
