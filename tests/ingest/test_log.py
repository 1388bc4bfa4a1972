"""The shared reader helpers of aigtool.ingest.log."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aigtool.ingest import log
from aigtool.ingest.records import FootForce, Record, Transform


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
    assert sum(log._backwards(b, last) for b in blocks) == _one_by_one(blocks)


def test_time_backwards_beyond_int64() -> None:
    recs: list[Record] = [FootForce(2**70, "LF", np.zeros(3), "/a"),
                          FootForce(5, "LF", np.zeros(3), "/a")]
    assert log._backwards(recs, {}) == 1
