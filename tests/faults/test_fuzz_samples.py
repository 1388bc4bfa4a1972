"""The fuzz campaign of issue 10, kept in the suite: the sample logs cut, flipped and repeated.

Hypothesis damages parcours.mcap and parcours.bag (a cut anywhere, one flipped bit anywhere, a
chunk written twice) and requires, of every copy:

- no traceback: records, or an IngestError of one line that names the place (a byte offset);
- every message of the chunks that end before the damage (in the data, before the summary or
  the index) is read;
- a repeated chunk is read once: the messages are those of the intact log, in its order.

Bounded by the number of examples (``max_examples``), not by time; a few seconds each on an
idle machine. tests/ingest/test_damage.py does the same on a small simulated MCAP with more
examples.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.mcapfile import McapContainer, McapLog
from aigtool.ingest.rosbag1 import Rosbag1Log, _read_record

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_logs" / "parcours"
PLACE = re.compile(r"byte [\d,]+|first bytes|index_pos")

Message = tuple[int, int, bytes]


@dataclass
class Sample:
    """An intact sample log: its bytes, its messages, and each chunk with its messages."""

    name: str
    data: bytes
    messages: list[Message]
    chunks: list[tuple[int, int, list[Message]]]  # (offset, end, messages)
    data_end: int  # where the chunks end: the summary (MCAP) or the index (ROS 1) follows


def _mcap_sample() -> Sample:
    data = (SAMPLES / "parcours.mcap").read_bytes()
    c = McapContainer(data, "intact")
    chunks, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 2:  # Footer
            break
        if op == 6:  # Chunk
            msgs = c._parse_chunk(*c._chunk_body(data[pos + 9:pos + 9 + length], pos))
            chunks.append((pos, pos + 9 + length, msgs))
        pos += 9 + length
    return Sample("parcours.mcap", data, list(c.messages()), chunks, chunks[-1][1])


def _ros1_sample() -> Sample:
    path = SAMPLES / "parcours.bag"
    data = path.read_bytes()
    log = Rosbag1Log(path, Config())
    chunks = []
    with path.open("rb") as f:
        for ch in sorted(log._chunks, key=lambda c: c.pos):
            end = _read_record(f, ch.pos, len(data), "intact").end
            chunks.append((ch.pos, end, log._chunk_messages(f, ch.pos)))
    return Sample("parcours.bag", data, list(log._raw()), chunks, chunks[-1][1])


_SAMPLES: dict[str, Sample] = {}


def sample(kind: str) -> Sample:
    """Return the intact sample of `kind` (read once per session)."""
    if kind not in _SAMPLES:
        _SAMPLES[kind] = _mcap_sample() if kind == "mcap" else _ros1_sample()
    return _SAMPLES[kind]


def read(kind: str, blob: bytes, tmp: Path) -> list[Message] | None:
    """Return the messages of a damaged copy (its records decoded too), or None if refused."""
    p = tmp / ("fuzz.mcap" if kind == "mcap" else "fuzz.bag")
    p.write_bytes(blob)
    try:
        if kind == "mcap":
            log: McapLog | Rosbag1Log = McapLog(p, Config())
            got = list(log.container.messages())
        else:
            log = Rosbag1Log(p, Config())
            got = list(log._raw())
        for _ in log.record_blocks():
            pass
    except IngestError as exc:
        assert PLACE.search(str(exc)), str(exc)
        assert "\n" not in str(exc)
        return None
    return got


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
@settings(deadline=None, max_examples=12, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(data=st.data())
def test_a_damaged_sample_log_keeps_what_precedes_the_damage(tmp_path: Path, kind: str,
                                                             data: st.DataObject) -> None:
    s = sample(kind)
    how = data.draw(st.sampled_from(["cut", "flip", "repeat"]))
    if how == "repeat":
        start, end, _ = s.chunks[data.draw(st.integers(0, len(s.chunks) - 1))]
        got = read(kind, s.data[:end] + s.data[start:end] + s.data[end:], tmp_path)
        assert got == s.messages, "a chunk written twice is read once"
        return
    at = data.draw(st.integers(0, len(s.data) - 1))
    if how == "cut":
        blob = s.data[:at]
    else:
        b = bytearray(s.data)
        b[at] ^= 1 << data.draw(st.integers(0, 7))
        blob = bytes(b)
    got = read(kind, blob, tmp_path)
    if got is None or (how == "flip" and at >= s.data_end):
        return  # refused with a named place; or the summary / index is hit, which every
        # chunk depends on
    kept = set(got)
    before = [m for start, end, msgs in s.chunks if end <= at for m in msgs]
    assert all(m in kept for m in before), (
        f"{how} at byte {at:,}: {sum(m not in kept for m in before)} of the {len(before)} "
        "messages before the damage lost")
