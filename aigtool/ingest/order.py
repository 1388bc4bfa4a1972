"""The order records are applied in: time, then sensor kind, then arrival (one rule, one place).

Live and offline use the same rule: :class:`RecordOrder` releases records one at a time as a
stream arrives, :func:`order_records` runs it over an iterable, and :func:`sorted_records` is
the vectorised equivalent `build` uses (docs/pipeline.md).
"""

from __future__ import annotations

import dataclasses
import heapq
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from aigtool.ingest.records import Record, kind_order
from aigtool.ingest.table import RecordTable, kind_ranks, record_times

REORDER_WINDOW_NS = 1_000_000_000
"""A record more than this far behind the newest one seen is dropped as late (counted)."""

CLOCK_RESTART_NS = 100_000_000
"""On one robot clock that sends its frames in time order (the serial line), a record more than
this far behind the newest one seen is no reordering but a restart of the clock (a robot that
rebooted): it starts a new segment instead of being dropped (docs/pipeline.md)."""


STAMP_LIMIT_NS = 2**62
"""A record stamped at or beyond +-this (146 years from the epoch) is refused as a defect: no
clock gives such a stamp, and the differences of such stamps overflow int64."""


@dataclass
class OrderCounts:
    """What the order rule did besides ordering: clock restarts, stamps refused."""

    restarts: int = 0
    stamps_refused: int = 0


class RecordOrder:
    """The release rule of :func:`order_records`, one record at a time (for a live stream).

    :meth:`push` takes a record as it arrives, with an optional `tag` that comes back with it
    (a live session passes the arrival time); :meth:`ready` returns the records that can no
    longer be preceded by one still to come, in apply order; :meth:`drain` returns the rest at
    the end of the stream. ``late`` counts the records dropped for arriving too late.
    """

    def __init__(self, window_ns: int = REORDER_WINDOW_NS,
                 restart_ns: int | None = None) -> None:
        if window_ns < 0:
            raise ValueError(f"window_ns must be >= 0, got {window_ns}")
        if restart_ns is not None and restart_ns <= window_ns:
            raise ValueError(f"restart_ns must be > window_ns, got {restart_ns}")
        self.window_ns = window_ns
        self.restart_ns = restart_ns
        self.late = 0
        self.restarts = 0
        self.stamps_refused = 0
        self._offset = 0  # added to the stamps of the current segment
        self._seg_newest: int | None = None  # the newest stamp of the segment, as sent
        self._heap: list[tuple[int, int, int, Record, Any]] = []
        self._newest: int | None = None
        self._released: tuple[int, int] | None = None
        self._arrival = 0

    def push(self, rec: Record, tag: Any = None) -> None:
        """Take the next record of the stream; drop it (counted) if it comes too late."""
        arrival = self._arrival
        self._arrival += 1
        if not -STAMP_LIMIT_NS < rec.t_ns < STAMP_LIMIT_NS:
            self.stamps_refused += 1
            return
        if self.restart_ns is not None:
            shifted = self._segment(rec)
            if not -STAMP_LIMIT_NS < shifted.t_ns < STAMP_LIMIT_NS:
                self.stamps_refused += 1
                return
            rec = shifted
        t, kind = rec.t_ns, kind_order(rec)
        if self._released is not None and (t, kind) < self._released:
            self.late += 1
            return
        heapq.heappush(self._heap, (t, kind, arrival, rec, tag))
        if self._newest is None or t > self._newest:
            self._newest = t

    def _segment(self, rec: Record) -> Record:
        """Return `rec` on the time axis of its segment: a clock restart starts a new one."""
        t = rec.t_ns
        seg = self._seg_newest
        assert self.restart_ns is not None
        if seg is not None and t < seg - self.restart_ns and self._newest is not None:
            # The new segment follows every record held or applied, past the window.
            self.restarts += 1
            self._offset = self._newest + self.window_ns + 1 - t
            seg = None
        if seg is None or t > seg:
            self._seg_newest = t
        if self._offset:
            rec = dataclasses.replace(rec, t_ns=t + self._offset)
        return rec

    def ready(self) -> list[tuple[Record, Any]]:
        """Return the records (with their tags) that are due, in apply order."""
        out: list[tuple[Record, Any]] = []
        heap = self._heap
        if self._newest is None:
            return out
        limit = self._newest - self.window_ns
        while heap and heap[0][0] < limit:
            t, kind, _, rec, tag = heapq.heappop(heap)
            self._released = (t, kind)
            out.append((rec, tag))
        return out

    def drain(self) -> list[tuple[Record, Any]]:
        """Return every record still held, in apply order (the end of the stream)."""
        out: list[tuple[Record, Any]] = []
        while self._heap:
            t, kind, _, rec, tag = heapq.heappop(self._heap)
            self._released = (t, kind)
            out.append((rec, tag))
        return out


def order_records(records: Iterable[Record], window_ns: int = REORDER_WINDOW_NS,
                  late: list[int] | None = None, restart_ns: int | None = None,
                  counts: OrderCounts | None = None) -> Iterator[Record]:
    """Yield records in apply order: time, then sensor kind, then arrival.

    A record is held until every record that could still precede it has arrived: one whose
    time lies more than `window_ns` behind the newest time seen so far is released. A record
    that arrives later than that (its time already behind the released ones) is dropped and
    counted in ``late[0]``. The same rule (:class:`RecordOrder`) runs offline and live, so a
    live session and the build of its capture apply the same records in the same order.
    With `restart_ns`, a record that far behind the newest one restarts the clock: it and the
    records after it form a new segment, re-stamped to follow the previous one. A record
    stamped beyond :data:`STAMP_LIMIT_NS` is refused. Both are counted in `counts`.
    """
    order = RecordOrder(window_ns, restart_ns)
    for rec in records:
        order.push(rec)
        for r, _ in order.ready():
            yield r
    for r, _ in order.drain():
        yield r
    if late is not None:
        late[0] += order.late
    if counts is not None:
        counts.restarts += order.restarts
        counts.stamps_refused += order.stamps_refused


def sorted_records(records: Sequence[Record], window_ns: int = REORDER_WINDOW_NS,
                   restart_ns: int | None = None, counts: OrderCounts | None = None
                   ) -> tuple[Sequence[Record], int]:
    """Return `records` in the order :func:`order_records` gives, and how many were late.

    A :class:`~aigtool.ingest.table.RecordTable` gives a table (no record made) when the
    stable sort applies, else a list, as any other sequence gives.

    The offline equivalent of :func:`order_records` (`restart_ns` and `counts` as there). A
    record can only be late, or restart the clock, if its time lies more than `window_ns`
    behind the newest time before it; when no record does and no stamp is refused (the usual
    case) a stable sort gives the same order at a fraction of the cost of the heap.
    """
    n = len(records)
    if n == 0:
        return [], 0
    t = record_times(records)
    refused = bool(((t >= STAMP_LIMIT_NS) | (t <= -STAMP_LIMIT_NS)).any())
    newest_before = np.maximum.accumulate(t)[:-1]
    if refused or (n > 1 and bool((t[1:] < newest_before - window_ns).any())):
        late = [0]
        out = list(order_records(records, window_ns, late, restart_ns, counts))
        return out, late[0]
    order = np.lexsort((np.arange(n), kind_ranks(records), t))
    if isinstance(records, RecordTable):  # the columns stay columns (ingest/table.py)
        return records.take(order), 0
    return [records[i] for i in order.tolist()], 0
