"""The shared reader helpers of aigtool.ingest.log."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.ingest.backwards import count_backwards
from aigtool.ingest.records import FootForce, Record, Transform
from aigtool.ingest.table import FootRows, RecordTable


def _one_by_one(blocks: list[list[Record]]) -> int:
    last: dict[Any, int] = {}
    count = 0
    for block in blocks:
        for rec in block:
            key = (rec.source, rec.child if type(rec) is Transform else "")
            if rec.t_ns < last.get(key, rec.t_ns):
                count += 1
            last[key] = rec.t_ns
    return count


@pytest.mark.parametrize("seed", range(20))
def test_time_backwards_counts_per_stream_across_blocks(seed: int) -> None:
    rng = np.random.default_rng(seed)
    recs: list[Record] = []
    for i in range(int(rng.integers(0, 400))):
        t = int(rng.integers(0, 50)) * 10 + i * int(rng.integers(0, 3))
        if rng.random() < 0.3:
            recs.append(Transform(t, "odom", str(rng.choice(["a", "b"])), np.zeros(3),
                                  np.array([0.0, 0.0, 0.0, 1.0]), False,
                                  str(rng.choice(["/tf", "/tf2"]))))
        else:
            recs.append(FootForce(t, "LF", np.zeros(3), str(rng.choice(["/a", "/b", "/tf"]))))
    cuts = sorted(rng.integers(0, len(recs) + 1, size=int(rng.integers(0, 6))).tolist())
    blocks = [recs[a:b] for a, b in zip([0, *cuts], [*cuts, len(recs)], strict=True)]
    last: dict[Any, int] = {}
    assert sum(count_backwards(b, last) for b in blocks) == _one_by_one(blocks)
    # the same blocks as tables, the foot forces of each source in Rows (one stream each)
    last = {}
    assert sum(count_backwards(_as_table(b), last) for b in blocks) == _one_by_one(blocks)


def _as_table(block: list[Record]) -> RecordTable:
    """The records of `block` as a table: each source's foot forces one FootRows, in order."""
    parts: list[Any] = []
    places: list[list[int]] = []
    by_source: dict[str, int] = {}
    for i, r in enumerate(block):
        if type(r) is FootForce:
            k = by_source.setdefault(r.source, len(parts))
            if k == len(parts):
                parts.append([])
                places.append([])
            parts[k].append(r)
            places[k].append(i)
        else:
            parts.append([r])
            places.append([i])
    rows: list[Any] = [FootRows(np.array([r.t_ns for r in p], dtype=np.int64), "LF",
                                np.zeros((len(p), 3)), p[0].source)
                       if type(p[0]) is FootForce else p for p in parts]
    at = np.array([i for p in places for i in p], dtype=np.int64)
    table = RecordTable(rows).take(np.argsort(at, kind="stable"))
    assert [(r.t_ns, r.source) for r in table] == [(r.t_ns, r.source) for r in block]
    return table


def test_time_backwards_beyond_int64() -> None:
    recs: list[Record] = [FootForce(2**70, "LF", np.zeros(3), "/a"),
                          FootForce(5, "LF", np.zeros(3), "/a")]
    assert count_backwards(recs, {}) == 1
