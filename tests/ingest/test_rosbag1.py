"""ROS 1 bag reader: bags built byte by byte with the quirks found in the wild, rosbags' bags."""

from __future__ import annotations

import bz2
import random
import struct
from pathlib import Path
from typing import Any

import pytest
from synthetic import synthetic_records

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import strict_reading
from aigtool.ingest.ros.encode import encode_records, ros1_definition
from aigtool.ingest.ros.names import ros1_msgtype
from aigtool.ingest.rosbag1 import Rosbag1Log
from aigtool.ingest.writers import write_log

DATA = Path(__file__).resolve().parents[1] / "data"


# ---------------------------------------------------------------- a bag builder

def record(fields: dict[str, bytes], data: bytes, *, data_len: int | None = None) -> bytes:
    """One bag record: header fields `name=value`, then data (with an optional wrong length)."""
    head = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v
                    for k, v in fields.items())
    n = len(data) if data_len is None else data_len
    return struct.pack("<I", len(head)) + head + struct.pack("<I", n) + data


def u32(v: int) -> bytes:
    return struct.pack("<I", v)


def time_(t_ns: int) -> bytes:
    return struct.pack("<II", *divmod(t_ns, 10**9))


def conn_record(cid: int, topic: str, msgtype: str) -> bytes:
    text, md5 = ros1_definition(msgtype)
    inner = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v
                     for k, v in {"topic": topic.encode(), "type": ros1_msgtype(
                         msgtype).encode(), "md5sum": md5.encode(),
                         "message_definition": text.encode(), "callerid": b"/t"}.items())
    return record({"op": b"\x07", "conn": u32(cid), "topic": topic.encode()}, inner)


def build_bag(msgs: list[tuple[int, int, bytes]], conns: dict[int, tuple[str, str]], *,
              chunks: list[list[int]] | None = None, compression: str = "none",
              wrong_index_len: bool = False, padding: int = 0, indexed: bool = True,
              tail: bytes = b"") -> bytes:
    """A ROS 1 bag v2.0: `msgs` (conn, t_ns, data) in chunks (lists of message indices)."""
    chunks = chunks if chunks is not None else [list(range(len(msgs)))]
    out = bytearray(b"#ROSBAG V2.0\n")
    header_at = len(out)
    out += record({"op": b"\x03", "index_pos": bytes(8), "conn_count": u32(0),
                   "chunk_count": u32(0)}, b" " * 100)
    infos = []
    for ci, members in enumerate(chunks):
        body = bytearray()
        if ci == 0:
            for cid, (topic, msgtype) in conns.items():
                body += conn_record(cid, topic, msgtype)
        offsets: dict[int, list[tuple[int, int]]] = {}
        for i in members:
            cid, t, data = msgs[i]
            offsets.setdefault(cid, []).append((t, len(body)))
            body += record({"op": b"\x02", "conn": u32(cid), "time": time_(t)}, data)
        packed = bz2.compress(bytes(body)) if compression == "bz2" else bytes(body)
        pos = len(out)
        out += record({"op": b"\x05", "compression": compression.encode(),
                       "size": u32(len(body))}, packed)
        for cid, items in offsets.items():
            entries = b"".join(time_(t) + u32(o) for t, o in items)
            out += record({"op": b"\x04", "ver": u32(1), "conn": u32(cid),
                           "count": u32(len(items))}, entries,
                          data_len=len(entries) + 2224 if wrong_index_len else None)
        times = [msgs[i][1] for i in members]
        infos.append((pos, min(times), max(times), {c: len(v) for c, v in offsets.items()}))
    out += bytes(padding)
    index_pos = len(out)
    if indexed:
        for cid, (topic, msgtype) in conns.items():
            out += conn_record(cid, topic, msgtype)
        for pos, lo, hi, counts in infos:
            out += record({"op": b"\x06", "ver": u32(1), "chunk_pos": struct.pack("<Q", pos),
                           "start_time": time_(lo), "end_time": time_(hi),
                           "count": u32(len(counts))},
                          b"".join(u32(c) + u32(n) for c, n in counts.items()))
    out += tail
    hdr = record({"op": b"\x03", "index_pos": struct.pack("<Q", index_pos if indexed else 0),
                  "conn_count": u32(len(conns)), "chunk_count": u32(len(chunks))}, b" " * 100)
    out[header_at:header_at + len(hdr)] = hdr
    return bytes(out)


def sample(seconds: float = 0.4) -> tuple[list[tuple[int, int, bytes]], dict[int, tuple[str, str]]]:
    """Messages of the synthetic stream as (conn, t_ns, ROS 1 bytes), with their connections."""
    conns: dict[str, int] = {}
    types: dict[int, tuple[str, str]] = {}
    msgs = []
    for out in encode_records(synthetic_records(seconds), Config(), cdr=False):
        if out.topic not in conns:
            conns[out.topic] = len(conns)
            types[conns[out.topic]] = (out.topic, out.msgtype)
        msgs.append((conns[out.topic], out.t_ns, out.data))
    return msgs, types


def rosbags_messages(path: Path) -> list[tuple[int, str, bytes]]:
    from rosbags.rosbag1 import Reader

    with Reader(path) as r:
        return [(t, c.topic, bytes(d)) for c, t, d in r.messages()]


def our_messages(log: Rosbag1Log) -> list[tuple[int, str, bytes]]:
    topic = {c.key: c.topic for c in log.connections}
    return [(t, topic[k], bytes(d)) for t, k, d in log._raw()]


def write(tmp_path: Path, data: bytes, name: str = "x.bag") -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


def fuzz_reader(tmp_path: Path, data: bytes, opener: Any, n: int = 60, seed: int = 0) -> int:
    """Open and read truncated and bit-flipped copies: each reads or raises IngestError.

    Returns the number of copies that raised (the broken ones the reader noticed).
    """
    rnd = random.Random(seed)
    size = len(data)
    cases = [data[:c] for c in sorted({*range(0, 64, 3), *rnd.sample(range(size), n),
                                       *range(max(0, size - 120), size, 4)})]
    for off in sorted(rnd.sample(range(size), n)):
        b = bytearray(data)
        b[off] ^= 1 << rnd.randrange(8)
        cases.append(bytes(b))
    p = tmp_path / "fuzz.bin"
    errors = 0
    for i, blob in enumerate(cases):
        p.write_bytes(blob)
        try:
            log = opener(p)
            sum(1 for _ in log.message_times())
            sum(1 for _ in log.records())
        except IngestError as exc:
            assert "\n" not in str(exc) and str(p) in str(exc), (i, str(exc))
            errors += 1
        except Exception as exc:  # pragma: no cover - the assertion reports it
            raise AssertionError(f"case {i}: {type(exc).__name__}: {exc}") from exc
    return errors


# ---------------------------------------------------------------- reading

def test_built_bag_reads_like_rosbags(tmp_path: Path) -> None:
    msgs, conns = sample()
    p = write(tmp_path, build_bag(msgs, conns, chunks=[list(range(0, 60)),
                                                      list(range(60, len(msgs)))]))
    log = Rosbag1Log(p, Config())
    assert our_messages(log) == rosbags_messages(p)
    assert log.message_count == len(msgs)
    assert (log.start_ns, log.end_ns) == (msgs[0][1], msgs[-1][1])
    assert "2 chunks (none), indexed" in log.detail


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
def test_rosbags_written_bags(tmp_path: Path, compression: str | None) -> None:
    recs = synthetic_records(1.0)
    p = write_log(recs, tmp_path / "x.bag", "ros1", cfg=Config(), compression=compression)
    log = Rosbag1Log(p, Config())
    assert our_messages(log) == rosbags_messages(p)
    back = list(log.records())
    assert len(back) == sum(1 for r in recs if type(r).__name__ != "ScanRequest")
    assert f"({compression or 'lz4'})" in log.detail


def test_index_data_with_a_wrong_data_len(tmp_path: Path) -> None:
    # scan_tools' laser_scan_matcher demo.bag: rosbags asserts; the index is not needed.
    from rosbags.rosbag1 import Reader

    msgs, conns = sample()
    p = write(tmp_path, build_bag(msgs, conns, wrong_index_len=True, padding=2224 * 2))
    with pytest.raises(AssertionError), Reader(p) as r:
        list(r.messages())
    log = Rosbag1Log(p, Config())
    assert [m[0] for m in log._raw()] == [m[1] for m in msgs]


def test_zero_padding_before_the_index(tmp_path: Path) -> None:
    # PlotJuggler's fake_joint_state.bag: ~43 zero bytes between the last record and index_pos.
    msgs, conns = sample()
    p = write(tmp_path, build_bag(msgs, conns, padding=43))
    log = Rosbag1Log(p, Config())
    assert our_messages(log) == rosbags_messages(p)


def test_multiple_connections_per_topic(tmp_path: Path) -> None:
    msgs, conns = sample(0.2)
    # Connection 100 is a second publisher on the joint states topic.
    js = next(c for c, (t, _) in conns.items() if t == "/joint_states")
    conns[100] = conns[js]
    msgs = [(100 if i % 2 and c == js else c, t, d) for i, (c, t, d) in enumerate(msgs)]
    p = write(tmp_path, build_bag(msgs, conns))
    log = Rosbag1Log(p, Config())
    info = {t.name: t for t in log.topics}["/joint_states"]
    assert info.connections == 2
    assert info.count == sum(1 for c, _, _ in msgs if c in (js, 100))
    assert sum(1 for r in log.records() if r.source == "/joint_states") == info.count


def test_fixture_with_two_connections_on_one_topic() -> None:
    log = Rosbag1Log(DATA / "rosbag2_bag_v2_test_bag_multiple_connections.bag", Config())
    topics = {t.name: (t.count, t.connections) for t in log.topics}
    assert topics["/int_test_topic"] == (2, 2) and topics["/test_topic"] == (2, 2)
    assert log.message_count == 6 and len(log.connections) == 5
    assert our_messages(log) == rosbags_messages(
        DATA / "rosbag2_bag_v2_test_bag_multiple_connections.bag")


def test_bag_without_messages() -> None:
    log = Rosbag1Log(DATA / "rosbagjs_no-messages.bag", Config())
    assert (log.message_count, log.start_ns, log.end_ns, log.topics) == (0, None, None, [])
    assert list(log.records()) == []


def test_overlapping_chunks_come_out_in_time_order(tmp_path: Path) -> None:
    msgs, conns = sample()
    idx = list(range(len(msgs)))
    rnd = random.Random(1)
    rnd.shuffle(idx)
    chunks = [sorted(idx[: len(idx) // 2]), sorted(idx[len(idx) // 2:])]
    p = write(tmp_path, build_bag(msgs, conns, chunks=chunks))
    times = [t for t, _, _ in our_messages(Rosbag1Log(p, Config()))]
    assert times == sorted(m[1] for m in msgs)


def test_unindexed_bag_is_scanned(tmp_path: Path) -> None:
    # A recording that was killed: index_pos 0, and the last record cut off.
    msgs, conns = sample()
    full = build_bag(msgs, conns, chunks=[list(range(0, 50)), list(range(50, len(msgs)))],
                     indexed=False)
    second = full.find(b"compression=none", full.find(b"compression=none") + 1)
    p = write(tmp_path, full[: second + 300])  # into the second chunk
    log = Rosbag1Log(p, Config())
    assert "not indexed" in log.detail
    assert log.message_count == 50
    assert [m[0] for m in log._raw()] == [m[1] for m in msgs[:50]]
    assert log.defects.bytes_skipped > 0
    assert any("recording interrupted" in n for n in log.defects.notes)


def test_bz2_chunks(tmp_path: Path) -> None:
    msgs, conns = sample()
    p = write(tmp_path, build_bag(msgs, conns, compression="bz2"))
    assert our_messages(Rosbag1Log(p, Config())) == rosbags_messages(p)


# ---------------------------------------------------------------- broken bags

def test_format_1_2_is_refused_in_one_line(tmp_path: Path) -> None:
    p = write(tmp_path, b"#ROSRECORD V1.2\n" + bytes(200))
    with pytest.raises(IngestError, match=r"^.*x\.bag: ROS bag format 1\.2 \(#ROSRECORD V1\.2\) "
                                          r"is not supported; convert it"):
        Rosbag1Log(p, Config())


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda b: b"#ROSBAG V3.0\n" + b[13:], r"not a ROS 1 bag"),
    (lambda b: b[:-20], r"(runs past the end|file ends inside)"),
    (lambda b: b.replace(b"compression=none", b"compression=zzzz", 1),
     r"unsupported compression 'zzzz'"),
    (lambda b: b.replace(b"op=\x05", b"op=\x09", 1), r"expected a chunk record \(op 5\)"),
])
def test_broken_bags(tmp_path: Path, mutate: Any, match: str) -> None:
    msgs, conns = sample(0.2)
    p = write(tmp_path, mutate(build_bag(msgs, conns)))
    with strict_reading(), pytest.raises(IngestError, match=match):
        log = Rosbag1Log(p, Config())
        list(log.records())
    # Without --strict: a container the reader can still walk is read up to the damage.
    try:
        log = Rosbag1Log(p, Config())
        list(log.records())
    except IngestError as exc:
        assert "not a ROS 1 bag" in str(exc)
    else:
        assert log.defects.bytes_skipped > 0 or log.defects.notes


def test_truncated_indexed_bag_keeps_every_complete_chunk(tmp_path: Path) -> None:
    msgs, conns = sample(1.0)
    groups = [list(range(i, min(i + 10, len(msgs)))) for i in range(0, len(msgs), 10)]
    data = build_bag(msgs, conns, chunks=groups)
    whole = Rosbag1Log(write(tmp_path, data), Config())
    times = [m[0] for m in whole._raw()]
    for cut in (len(data) - 1, len(data) * 2 // 3, len(data) // 3):
        p = write(tmp_path, data[:cut])
        with strict_reading(), pytest.raises(IngestError, match=r"byte [\d,]+|index_pos"):
            Rosbag1Log(p, Config())
        log = Rosbag1Log(p, Config())
        got = [m[0] for m in log._raw()]
        assert got == times[:len(got)] and len(got) > 0
        assert any("index unreadable" in n for n in log.defects.notes)


def test_index_pos_past_the_end(tmp_path: Path) -> None:
    msgs, conns = sample(0.2)
    data = bytearray(build_bag(msgs, conns))
    at = data.find(b"index_pos=") + len(b"index_pos=")
    struct.pack_into("<Q", data, at, 10**9)
    p = write(tmp_path, bytes(data))
    with strict_reading(), pytest.raises(IngestError,
                                         match=r"index_pos 1,000,000,000 lies past the end"):
        Rosbag1Log(p, Config())
    assert Rosbag1Log(p, Config()).message_count == len(msgs)


def test_bad_bz2_data(tmp_path: Path) -> None:
    msgs, conns = sample(0.2)
    data = bytearray(build_bag(msgs, conns, compression="bz2"))
    at = data.find(b"BZh")
    for i in range(at + 20, at + 60):
        data[i] ^= 0xA5
    p = write(tmp_path, bytes(data))
    with strict_reading(), pytest.raises(IngestError, match=r"chunk at byte [\d,]+: bad bz2 data"):
        list(Rosbag1Log(p, Config()).records())
    log = Rosbag1Log(p, Config())
    list(log.records())
    assert any("bad bz2 data" in n and "bytes skipped" in n for n in log.defects.notes)


def test_message_on_an_unknown_connection(tmp_path: Path) -> None:
    msgs, conns = sample(0.2)
    msgs = [(55 if i == 3 else c, t, d) for i, (c, t, d) in enumerate(msgs)]
    p = write(tmp_path, build_bag(msgs, conns))
    with pytest.raises(IngestError, match="connection 55, which no connection record defines"):
        Rosbag1Log(p, Config())


@pytest.mark.parametrize("compression", [None, "bz2"])
def test_truncated_or_flipped_bags_read_or_raise_ingest_error(tmp_path: Path,
                                                              compression: str | None) -> None:
    p = write_log(synthetic_records(0.3), tmp_path / "x.bag", "ros1", cfg=Config(),
                  compression=compression)
    assert fuzz_reader(tmp_path, p.read_bytes(), lambda q: Rosbag1Log(q, Config())) > 0


def test_truncated_or_flipped_built_bags(tmp_path: Path) -> None:
    msgs, conns = sample(0.2)
    data = build_bag(msgs, conns, chunks=[list(range(0, 30)), list(range(30, len(msgs)))])
    assert fuzz_reader(tmp_path, data, lambda q: Rosbag1Log(q, Config()), seed=3) > 0
