"""Issue 10 item 6 for ROS 1 bags: a repeated chunk or message is read once and reported.

The bags are assembled here record by record (uncompressed chunks, an index or none), from the
messages of a bag the project's writer wrote, so that a chunk can be written twice, or a chunk
can begin with messages the one before it already holds (a writer's retry).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import strict_reading
from aigtool.ingest.ros.reader import RosConnection
from aigtool.ingest.rosbag1 import Rosbag1Log
from aigtool.ingest.writers import write_log
from aigtool.report.files import load_map
from aigtool.sim.simulate import settings_from_config, simulate

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(REPO))
NS = 1_000_000_000

Message = tuple[int, int, bytes]


def _field(name: str, value: bytes) -> bytes:
    item = name.encode() + b"=" + value
    return struct.pack("<I", len(item)) + item


def _record(fields: dict[str, bytes], data: bytes) -> bytes:
    head = b"".join(_field(k, v) for k, v in fields.items())
    return struct.pack("<I", len(head)) + head + struct.pack("<I", len(data)) + data


def _stamp(t_ns: int) -> bytes:
    return struct.pack("<II", t_ns // NS, t_ns % NS)


def _connection(c: RosConnection) -> bytes:
    ros1_type = c.msgtype.replace("/msg/", "/")
    data = (_field("type", ros1_type.encode()) + _field("md5sum", c.digest.encode())
            + _field("message_definition", c.definition.encode()))
    return _record({"op": b"\x07", "conn": struct.pack("<I", c.key),
                    "topic": c.topic.encode()}, data)


def assemble_bag(chunks: list[list[Message]], conns: list[RosConnection], *,
                 indexed: bool = True) -> tuple[bytes, list[int]]:
    """Return a ROS 1 bag of `chunks` (uncompressed) and the byte offset of each chunk."""
    conn_records = b"".join(_connection(c) for c in conns)
    header_len = len(_record({"op": b"\x03", "index_pos": bytes(8), "conn_count": bytes(4),
                              "chunk_count": bytes(4)}, b""))
    pos = 13 + header_len
    body, infos, offsets = b"", b"", []
    for i, msgs in enumerate(chunks):
        content = (conn_records if i == 0 else b"") + b"".join(
            _record({"op": b"\x02", "conn": struct.pack("<I", cid), "time": _stamp(t)}, data)
            for t, cid, data in msgs)
        chunk = _record({"op": b"\x05", "compression": b"none",
                         "size": struct.pack("<I", len(content))}, content)
        counts: dict[int, int] = {}
        for _t, cid, _ in msgs:
            counts[cid] = counts.get(cid, 0) + 1
        infos += _record({"op": b"\x06", "ver": struct.pack("<I", 1),
                          "chunk_pos": struct.pack("<Q", pos),
                          "start_time": _stamp(min(m[0] for m in msgs)),
                          "end_time": _stamp(max(m[0] for m in msgs)),
                          "count": struct.pack("<I", len(counts))},
                         b"".join(struct.pack("<II", k, n) for k, n in sorted(counts.items())))
        offsets.append(pos)
        body += chunk
        pos += len(chunk)
    index_pos = pos if indexed else 0
    header = _record({"op": b"\x03", "index_pos": struct.pack("<Q", index_pos),
                      "conn_count": struct.pack("<I", len(conns) if indexed else 0),
                      "chunk_count": struct.pack("<I", len(chunks) if indexed else 0)}, b"")
    assert len(header) == header_len
    return b"#ROSBAG V2.0\n" + header + body + (conn_records + infos if indexed else b""), offsets


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Message], list[RosConnection]]:
    """The messages and connections of 6 s of the simulated walk, as a ROS 1 bag holds them."""
    cfg = Config()
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=6.0), cfg)
    bag = write_log(sim.log_records, tmp_path_factory.mktemp("src") / "walk.bag", "ros1",
                    cfg=cfg)
    log = Rosbag1Log(bag, cfg)
    return list(log._raw()), log.connections


def _split(msgs: list[Message], n: int) -> list[list[Message]]:
    size = -(-len(msgs) // n)
    return [msgs[i:i + size] for i in range(0, len(msgs), size)]


def _read(path: Path, data: bytes) -> tuple[list[Message], Rosbag1Log]:
    """Return the messages of the bag `data` written at `path`, and its reader."""
    path.write_bytes(data)
    log = Rosbag1Log(path, Config())
    return list(log._raw()), log


@pytest.mark.parametrize("indexed", [True, False])
def test_a_chunk_written_twice_is_read_once_and_reported(
        tmp_path: Path, source: tuple[list[Message], list[RosConnection]],
        indexed: bool) -> None:
    msgs, conns = source
    chunks = _split(msgs, 6)
    data, at = assemble_bag(chunks[:3] + [chunks[2]] + chunks[3:], conns, indexed=indexed)
    p = tmp_path / "twice.bag"
    got, log = _read(p, data)
    assert got == msgs
    assert log.message_count == len(msgs), "the repeat is not counted either"
    assert f"chunk at byte {at[3]:,} repeats the one at byte {at[2]:,}: read once" in \
        log.defects.notes, log.defects.notes
    with strict_reading(), pytest.raises(IngestError, match=f"byte {at[3]:,} repeats"):
        list(Rosbag1Log(p, Config())._raw())


@pytest.mark.parametrize("indexed", [True, False])
def test_messages_a_chunk_repeats_from_the_one_before_are_read_once(
        tmp_path: Path, source: tuple[list[Message], list[RosConnection]],
        indexed: bool) -> None:
    msgs, conns = source
    chunks = _split(msgs, 4)
    # A writer's retry: chunk 2 begins again with the last 25 messages of chunk 1.
    chunks[2] = chunks[1][-25:] + chunks[2]
    data, at = assemble_bag(chunks, conns, indexed=indexed)
    p = tmp_path / "retry.bag"
    got, log = _read(p, data)
    assert got == msgs
    assert (f"chunk at byte {at[2]:,}: 25 message(s) repeat those of the chunk at byte "
            f"{at[1]:,} (same connection, time and bytes): read once") in log.defects.notes, \
        log.defects.notes
    with strict_reading(), pytest.raises(IngestError, match="25 message.s. repeat"):
        list(Rosbag1Log(p, Config())._raw())


def test_the_same_bytes_twice_within_one_chunk_are_kept(
        tmp_path: Path, source: tuple[list[Message], list[RosConnection]]) -> None:
    # Within one tick of a simulated clock a publisher may send the same bytes twice.
    msgs, conns = source
    chunks = _split(msgs, 3)
    chunks[1] = chunks[1][:10] + [chunks[1][9]] + chunks[1][10:]
    data, _ = assemble_bag(chunks, conns)
    got, log = _read(tmp_path / "same.bag", data)
    assert len(got) == len(msgs) + 1
    assert not any("repeat" in n for n in log.defects.notes), log.defects.notes


def test_a_bag_with_a_repeated_chunk_builds_once(
        tmp_path: Path, source: tuple[list[Message], list[RosConnection]]) -> None:
    msgs, conns = source
    chunks = _split(msgs, 5)
    clean, _ = assemble_bag(chunks, conns)
    twice, at = assemble_bag(chunks[:2] + [chunks[1]] + chunks[2:], conns)
    (tmp_path / "clean.bag").write_bytes(clean)
    (tmp_path / "twice.bag").write_bytes(twice)
    for name in ("clean", "twice"):
        r = subprocess.run([sys.executable, "-m", "aigtool", "build", f"{name}.bag", "-o", name],
                           cwd=tmp_path, env=ENV, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    a = json.loads((tmp_path / "clean" / "summary.json").read_text())
    b = json.loads((tmp_path / "twice" / "summary.json").read_text())
    assert b["log"]["records"] == a["log"]["records"]
    assert b["sensors"] == a["sensors"]
    layers_a, _ = load_map(tmp_path / "clean" / "map.aig")
    layers_b, _ = load_map(tmp_path / "twice" / "map.aig")
    assert layers_a.keys() == layers_b.keys()
    assert all(np.array_equal(layers_a[k], layers_b[k], equal_nan=True) for k in layers_a), \
        "the same map"
    note = f"chunk at byte {at[2]:,} repeats the one at byte {at[1]:,}: read once"
    assert note in b["log"]["notes"]
    assert note in r.stdout
