"""A stream with a gap gives the same map however it is chunked (live and its rebuild agree).

Under load the virtual robot drops the frames the line cannot take: a live session then sees a
second or more of nothing, and its map differed from the rebuild of its capture (273 cells once,
tests/live/test_live.py::test_the_port_pulled_away_mid_run_gives_up_after_reconnect_and_saves_all).
The cause was the speed history carried between chunks: it kept the last second only, so the
first pose after a longer gap measured its speed from itself instead of from the pose before
the gap, and the motion status of the fuzzy rules came out different from a single chunk's.
"""

from __future__ import annotations

import numpy as np
import pytest

from aigtool.config import Config
from aigtool.ingest.order import sorted_records
from aigtool.ingest.serial import decode_bytes
from aigtool.pipeline import Pipeline
from aigtool.rules import load_rules
from aigtool.sim.simulate import settings_from_config, simulate


@pytest.fixture(scope="module")
def gap_records() -> list:
    """8 s of the walk as the serial line carries it, without its frames from 3.0 to 4.3 s."""
    cfg = Config()
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=8.0), cfg)
    records, _ = decode_bytes(sim.serial_bytes)
    t0 = records[0].t_ns
    kept = [r for r in records
            if not t0 + 3_000_000_000 <= r.t_ns < t0 + 4_300_000_000]
    assert len(kept) < len(records)
    ordered, late = sorted_records(kept, 0)
    assert late == 0
    return ordered


def _feed(records: list, sizes: list[int]) -> Pipeline:
    pipe = Pipeline(Config(), load_rules(None), pose_source="legs")
    i = k = 0
    while i < len(records):
        n = sizes[k % len(sizes)]
        pipe.feed(records[i:i + n])
        i, k = i + n, k + 1
    return pipe


@pytest.mark.parametrize("sizes", [[1], [7], [3, 250, 1, 40]])
def test_a_gap_in_the_stream_gives_the_same_map_in_any_chunks(gap_records: list,
                                                               sizes: list[int]) -> None:
    whole = _feed(gap_records, [len(gap_records)])
    parts = _feed(gap_records, sizes)
    assert whole.base_map is not None and parts.base_map is not None
    for layer in ("occ", "cred", "count", "t_last_ns"):
        a, b = getattr(whole.base_map, layer), getattr(parts.base_map, layer)
        assert np.array_equal(a, b), f"{layer}: {np.count_nonzero(a != b)} cells differ"
