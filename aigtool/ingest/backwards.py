"""The count of records whose time goes backwards within their stream (a log defect).

A stream is a topic, and a child frame on a TF topic (a TFMessage holds the transforms of
several broadcasters, each with its own clock). :func:`count_backwards` counts a block at a
time on arrays; a table's Rows (ingest/table.py) are one stream each, so their records are
not made.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.ingest.records import Record, Transform
from aigtool.ingest.table import RecordTable, Rows, record_times

__all__ = ["count_backwards"]


def count_backwards(block: Sequence[Record], last_ns: dict[Any, int]) -> int:
    """Return how many records of `block` lie before the previous one of their stream.

    `last_ns` holds the time of the last record of each stream so far; it is updated. A
    table's (ingest/table.py) Rows are one stream each, so their records are not made.
    """
    n = len(block)
    # One stream per topic, and per child frame on TF topics: a TFMessage holds the transforms
    # of several broadcasters, each with its own clock.
    try:
        t = record_times(block)
    except OverflowError:  # beyond int64: one by one
        count = 0
        for rec in block:
            key = _stream(rec)
            before = last_ns.get(key)
            if before is not None and rec.t_ns < before:
                count += 1
            last_ns[key] = rec.t_ns
        return count
    ids: dict[Any, int] = {}
    sid = _stream_ids(block, ids)
    order = np.argsort(sid, kind="stable")  # each stream's records, in block order
    s, ts = sid[order], t[order]
    first = np.ones(n, dtype=np.bool_)
    first[1:] = s[1:] != s[:-1]
    count = int(np.count_nonzero(~first[1:] & (ts[1:] < ts[:-1])))
    keys = list(ids)
    for j in np.flatnonzero(first).tolist():
        before = last_ns.get(keys[s[j]])
        if before is not None and ts[j] < before:
            count += 1
    last = np.ones(n, dtype=np.bool_)
    last[:-1] = first[1:]
    for j in np.flatnonzero(last).tolist():
        last_ns[keys[s[j]]] = int(ts[j])
    return count


def _stream(rec: Record) -> Any:
    """Return the stream of a record: its topic, and its child frame on a TF topic."""
    return (rec.source, rec.child) if type(rec) is Transform else rec.source


def _stream_ids(block: Sequence[Record], ids: dict[Any, int]) -> NDArray[np.int64]:
    """Return the stream number of each record of `block`; `ids` receives the numbering."""
    def numbers(recs: Iterable[Record], count: int) -> NDArray[np.int64]:
        return np.fromiter((ids.setdefault(k, len(ids)) for k in map(_stream, recs)),
                           dtype=np.int64, count=count)

    if not isinstance(block, RecordTable):
        return numbers(block, len(block))
    pieces = [np.full(len(p), ids.setdefault(p.source, len(ids)), dtype=np.int64)
              if isinstance(p, Rows) else numbers(p, len(p)) for p in block.parts]
    flat = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.int64)
    return flat[block.flat()]
