"""The chunk walk on offsets: messages as a RawBatch, read at the places the index gives.

docs/performance.md ("Reading: messages as offsets"). The places an MCAP file's MessageIndex
records and a ROS 1 bag's IndexData records give are hints: the messages read at them, and the
records walked between them, must be what the walk from the first byte gives, whatever the
hints are (right, shifted, missing, pointing inside a message, random), errors included.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest import mcap_chunk, rosbag1_chunk
from aigtool.ingest.mcapfile import McapContainer
from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.rosbag1 import Rosbag1Log, _read_record

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs" / "parcours"
DATA = ROOT / "tests" / "data"
REAL = Path("/work/shared/realdata")


def _mcap_files() -> list[Path]:
    files = [SAMPLES / "parcours.mcap", SAMPLES / "parcours_ros2" / "parcours_ros2.mcap",
             *sorted((DATA / "rosbags_rs_test_bag_mcap").glob("*.mcap"))]
    if REAL.exists():
        files += sorted(REAL.glob("**/*.mcap"))
    return files


def _bag_files() -> list[Path]:
    files = [SAMPLES / "parcours.bag", DATA / "rosbag2_bag_v2_test_bag_multiple_connections.bag"]
    if REAL.exists():
        files += sorted(REAL.glob("ros1/*.bag"))
    return files


def _columns(b: RawBatch) -> tuple[list[int], ...]:
    return (b.start.tolist(), b.length.tolist(), b.log_ns.tolist(), b.key.tolist())


def _mcap_chunks(path: Path) -> list[tuple[bytes, int, Any]]:
    """Return (records, offset, hints from the file's index) of every indexed chunk."""
    try:
        c = McapContainer(path, str(path))
    except IngestError:
        return []
    out = []
    with path.open("rb") as f:
        for ref in c._chunks:
            try:
                out.append(c._chunk_records(f, ref))
            except IngestError:
                continue
    return [x for x in out if x[0]]


def _walk_mcap(records: bytes, offset: int, hints: Any) -> tuple[Any, list[Any]]:
    learnt: list[Any] = []
    try:
        got = mcap_chunk.parse_chunk(records, offset, "f", lambda *a: learnt.append(a), hints)
    except IngestError as exc:
        return str(exc), learnt
    return _columns(got), learnt


@pytest.mark.parametrize("path", _mcap_files(), ids=lambda p: p.name)
def test_mcap_chunks_read_at_the_index_give_the_walk(path: Path) -> None:
    chunks = _mcap_chunks(path)
    for records, offset, hints in chunks:
        walk = _walk_mcap(records, offset, None)
        got = _walk_mcap(records, offset, hints)
        assert got[0] == walk[0] and set(got[1]) == set(walk[1])
        if hints is not None and len(hints):
            # the index's places hold: the messages are read there, not walked
            assert mcap_chunk._hinted(records, hints, offset, "f", lambda *a: None) is not None


def test_the_sample_chunks_are_read_at_their_index() -> None:
    # what makes the walk fast: the sample files have message indexes, and they are used
    chunks = _mcap_chunks(SAMPLES / "parcours.mcap")
    assert chunks and all(h is not None and len(h) > 100 for _, _, h in chunks)
    bag = Rosbag1Log(SAMPLES / "parcours.bag", Config())
    with (SAMPLES / "parcours.bag").open("rb") as f:
        for ch in bag._chunks:
            rec = _read_record(f, ch.pos, bag.size, bag.label)
            hints = rosbag1_chunk.index_data_starts(f.read(1 << 20), len(ch.counts))
            assert hints is not None and len(hints) == sum(ch.counts.values())
            assert rec.op == 5


def _damaged_hints(rng: np.random.Generator, hints: Any, n: int) -> list[Any]:
    """Return wrong hints: shifted, half of them, random places, inside messages, duplicated."""
    h = np.asarray(hints, dtype=np.int64)
    return [h + 1, h[::2], np.sort(rng.integers(0, max(n, 1), size=len(h))), h[1:] - 3,
            np.sort(np.concatenate([h, h[:5] + 9])), np.array([n + 10, -4], dtype=np.int64),
            np.sort(np.concatenate([h, [0, n - 1, n]]))]


@pytest.mark.parametrize("path", _mcap_files()[:2], ids=lambda p: p.name)
def test_wrong_mcap_hints_give_the_walk_all_the_same(path: Path) -> None:
    rng = np.random.default_rng(7)
    for records, offset, hints in _mcap_chunks(path)[:3]:
        walk = _walk_mcap(records, offset, None)[0]
        for bad in _damaged_hints(rng, hints, len(records)):
            assert _walk_mcap(records, offset, bad)[0] == walk


def _bag_chunks(path: Path) -> list[tuple[bytes, int, Any]]:
    """Return (decompressed chunk, chunk place, hints from its IndexData) of each chunk."""
    from aigtool.ingest.log import decompress_chunk

    try:
        bag = Rosbag1Log(path, Config())
    except IngestError:
        return []
    out = []
    with path.open("rb") as f:
        for ch in bag._chunks:
            rec = _read_record(f, ch.pos, bag.size, bag.label)
            hints = rosbag1_chunk.index_data_starts(f.read(1 << 20), len(ch.counts))
            comp = rec.fields.get("compression", b"").decode()
            size = int.from_bytes(rec.fields["size"], "little")
            buf = decompress_chunk("f", ch.pos, comp, rec.data, size, raw="none",
                                   codecs=("bz2", "lz4"))
            out.append((buf, ch.pos, hints))
    return out


def _walk_bag(buf: bytes, pos: int, hints: Any) -> tuple[Any, list[Any]]:
    conns: list[Any] = []
    try:
        got = rosbag1_chunk.parse_chunk(buf, pos, "f", lambda fl, d: conns.append((fl, d)),
                                        hints)
    except IngestError as exc:
        return str(exc), conns
    return _columns(got), conns


@pytest.mark.parametrize("path", _bag_files(), ids=lambda p: p.name)
def test_bag_chunks_read_at_their_index_data_give_the_walk(path: Path) -> None:
    rng = np.random.default_rng(3)
    for i, (buf, pos, hints) in enumerate(_bag_chunks(path)):
        walk = _walk_bag(buf, pos, None)
        got = _walk_bag(buf, pos, hints)
        assert got[0] == walk[0]
        assert {bytes(d) for _, d in got[1]} == {bytes(d) for _, d in walk[1]}
        if hints is not None and len(hints) > 1 and i < 3:
            # (a chunk of one message is walked: the layout is learnt from that message)
            assert rosbag1_chunk._hinted(buf, pos, "f", lambda *a: None, hints) is not None
            for bad in _damaged_hints(rng, hints, len(buf)):
                assert _walk_bag(buf, pos, bad)[0] == walk[0]


@settings(deadline=None, max_examples=40, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_a_flipped_byte_in_a_chunk_gives_the_walk_hinted_or_not(data: st.DataObject) -> None:
    # damage inside the records: the error (or the messages) of the walk, at the same place
    kind = data.draw(st.sampled_from(["mcap", "ros1"]))
    chunks = (_mcap_chunks(SAMPLES / "parcours.mcap") if kind == "mcap"
              else _bag_chunks(SAMPLES / "parcours.bag"))
    buf, pos, hints = chunks[data.draw(st.integers(0, len(chunks) - 1))]
    at = data.draw(st.integers(0, len(buf) - 1))
    bad = buf[:at] + bytes([data.draw(st.integers(0, 255))]) + buf[at + 1:]
    walk_one = _walk_mcap if kind == "mcap" else _walk_bag
    assert walk_one(bad, pos, hints)[0] == walk_one(bad, pos, None)[0]


def test_a_raw_batch_iterates_as_the_message_tuples() -> None:
    msgs = [(5, 2, b"abc"), (3, 1, b""), (9, 2, b"xyz12")]
    b = RawBatch.from_messages(msgs)
    assert list(b) == msgs and len(b) == 3 and b[2] == msgs[2]
    assert list(b.sorted_by_time()) == sorted(msgs, key=lambda m: m[0])
    two = RawBatch.merged([RawBatch.from_messages([(1, 1, b"a"), (5, 1, b"b")]),
                           RawBatch.from_messages([(1, 2, b"c"), (3, 2, b"d")])])
    assert list(two) == [(1, 1, b"a"), (1, 2, b"c"), (3, 2, b"d"), (5, 1, b"b")]
    assert b.rows(np.array([0, 2]), 3).tolist() == [list(b"abc"), list(b"xyz")]


def test_a_zstd_chunk_decodes_as_the_reference_decoder_does() -> None:
    # one frame through zstandard; two frames, a wrong size or bad data as backports.zstd has
    # it (the same bytes, the same error)
    import zstandard

    from aigtool.ingest.log import decompress_chunk, zstd_decompress

    a, b = b"abc" * 1000, bytes(range(256)) * 40
    one = zstandard.ZstdCompressor().compress(a)
    two = one + zstandard.ZstdCompressor(write_content_size=False).compress(b)

    def chunk(data: bytes, size: int) -> str | bytes:
        try:
            return decompress_chunk("f", 9, "zstd", data, size, raw="", codecs=("zstd",))
        except IngestError as exc:
            return str(exc)

    assert chunk(one, len(a)) == a == zstd_decompress(one)
    assert chunk(two, len(a) + len(b)) == a + b
    assert chunk(two, len(a)) == f"f: chunk at byte 9: decompressed to {len(a + b):,} bytes, " \
                                 f"its header says {len(a):,}"
    assert chunk(one, len(a) - 1) == chunk(one, len(a) + 1).replace(
        f"{len(a) + 1:,}", f"{len(a) - 1:,}")
    assert "bad zstd data" in str(chunk(one[:-5], len(a)))
