"""What a reader does with a damaged container: refuse it (``--strict``) or skip and report.

A robot that loses power leaves a log cut anywhere; a bad sector leaves one chunk whose CRC or
compressed frame does not check. Outside strict mode a reader keeps every complete chunk or
record before the damage, skips the damaged one and goes on where the container allows it, and
reports each place once in the log's :class:`~aigtool.ingest.records.LogDefects`: the bytes
lost, the CRC errors, and a note naming the byte offset and, where the container says, the log
time range that was lost (docs/formats.md, "Damaged logs").
"""

from __future__ import annotations

import hashlib
from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np

from aigtool.errors import IngestError
from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.records import LogDefects


class DamageLog:
    """Where a container is damaged: raise (strict) or count and note each place once.

    Parameters
    ----------
    label : str
        How errors and notes name the file.
    defects : LogDefects
        Where skipped bytes, CRC errors and notes go.
    strict : bool
        Raise an :class:`IngestError` at the first damage instead.
    """

    def __init__(self, label: str, defects: LogDefects, strict: bool) -> None:
        self.label = label
        self.defects = defects
        self.strict = strict
        self._places: set[int] = set()
        self._seen: dict[bytes, int] = {}

    def report(self, offset: int, nbytes: int, what: str, *, crc: bool = False,
               span: tuple[int, int] | None = None) -> None:
        """Record damage at `offset` (`what` names the place), or raise in strict mode.

        Raises
        ------
        IngestError
            In strict mode: ``"<file>: <what>"``.
        """
        if self.strict:
            raise IngestError(f"{self.label}: {what}")
        if offset in self._places:
            return
        self._places.add(offset)
        self.defects.bytes_skipped += nbytes
        self.defects.crc_errors += int(crc)
        lost = f", log time {span[0]} to {span[1]} ns lost" if span is not None else ""
        note = f"{what}: {nbytes:,} bytes skipped{lost}"
        if note not in self.defects.notes:
            self.defects.notes.append(note)

    def repeated(self, body: bytes, offset: int, what: str) -> bool:
        """Return whether `body` repeats one seen at another offset (then note it once).

        A chunk copied twice into a file (a writer's retry, a careless concatenation) would
        otherwise give its messages twice.
        """
        key = hashlib.blake2b(body, digest_size=16).digest()
        first = self._seen.setdefault(key, offset)
        if first == offset:
            return False
        if self.strict:
            raise IngestError(f"{self.label}: {what} at byte {offset:,} repeats the one at byte "
                              f"{first:,}")
        if offset not in self._places:
            self._places.add(offset)
            self.defects.notes.append(f"{what} at byte {offset:,} repeats the one at byte "
                                      f"{first:,}: read once")
        return True

    def repeated_messages(self, offset: int, count: int, first: int) -> None:
        """Note that `count` messages of the chunk at `offset` repeat those of the chunk at
        `first` (or raise in strict mode).

        Raises
        ------
        IngestError
            In strict mode: ``"<file>: chunk at byte N: ... repeat ..."``.
        """
        what = (f"chunk at byte {offset:,}: {count:,} message(s) repeat those of the chunk at "
                f"byte {first:,} (same connection, time and bytes)")
        if self.strict:
            raise IngestError(f"{self.label}: {what}")
        note = f"{what}: read once"
        if note not in self.defects.notes:
            self.defects.notes.append(note)


RawMessage = tuple[int, int, bytes]  # (log time ns, connection or channel id, data)


def _time(m: RawMessage) -> int:
    return m[0]


class RepeatedMessages:
    """Drops the messages of a chunk that repeat one of an earlier chunk, noting them once.

    A repeat has the same connection, log time and bytes as a message of another chunk (a
    chunk written again in whole or in part). Two such messages inside one chunk are kept: a
    publisher may send the same bytes twice within one tick of a simulated clock.

    The chunks come in the order of their start times, each with its messages in time order;
    only the messages that a later chunk can still repeat (those at or after the next chunk's
    start) are remembered, so chunks that do not overlap in time cost next to nothing.

    Parameters
    ----------
    damage : DamageLog
        Where the repeats are noted (or refused, in strict mode).
    """

    def __init__(self, damage: DamageLog) -> None:
        self.damage = damage
        self._seen: dict[RawMessage, int] = {}  # message -> offset of the chunk it came in
        self._oldest = self._newest = 0

    def take(self, offset: int, msgs: Any, start_ns: int,
             later_start_ns: int | None) -> Any:
        """Return `msgs` (the chunk at `offset`, from `start_ns` on) without the repeats.

        `later_start_ns` is the start time of the next chunk (None for the last one): the
        messages from it on are remembered for the chunks to come.
        """
        if isinstance(msgs, RawBatch):
            return self._take_batch(offset, msgs, start_ns, later_start_ns)
        seen = self._seen
        if seen and self._oldest < start_ns:  # what no chunk from here on can repeat
            self._seen = seen = {m: at for m, at in seen.items() if m[0] >= start_ns}
            self._oldest = min((m[0] for m in seen), default=0)
        if seen and msgs:
            k = bisect_right(msgs, self._newest, key=_time)
            kept = [m for m in msgs[:k] if seen.get(m, offset) == offset]
            if len(kept) < k:
                first = next(seen[m] for m in msgs[:k] if seen.get(m, offset) != offset)
                self.damage.repeated_messages(offset, k - len(kept), first)
                msgs = kept + msgs[k:]
        if later_start_ns is not None and msgs:
            k = bisect_left(msgs, later_start_ns, key=_time)
            if k < len(msgs):
                if not seen:
                    self._oldest, self._newest = msgs[k][0], msgs[-1][0]
                for m in msgs[k:]:
                    seen.setdefault(m, offset)
                self._oldest = min(self._oldest, msgs[k][0])
                self._newest = max(self._newest, msgs[-1][0])
        return msgs


    def _take_batch(self, offset: int, msgs: RawBatch, start_ns: int,
                    later_start_ns: int | None) -> RawBatch:
        """Return :meth:`take` of a batch (its messages in time order), as a batch.

        Only the messages a chunk before can repeat, and those a later chunk can, are made
        into tuples: none for chunks that do not overlap in time.
        """
        seen = self._seen
        if seen and self._oldest < start_ns:  # what no chunk from here on can repeat
            self._seen = seen = {m: at for m, at in seen.items() if m[0] >= start_ns}
            self._oldest = min((m[0] for m in seen), default=0)
        if seen and len(msgs):
            k = int(np.searchsorted(msgs.log_ns, self._newest, side="right"))
            head = [msgs[i] for i in range(k)]
            keep = [seen.get(m, offset) == offset for m in head]
            if not all(keep):
                first = next(seen[m] for m, kept in zip(head, keep, strict=True) if not kept)
                self.damage.repeated_messages(offset, k - sum(keep), first)
                msgs = msgs.take(np.concatenate([np.flatnonzero(keep),
                                                 np.arange(k, len(msgs), dtype=np.int64)]))
        if later_start_ns is not None and len(msgs):
            k = int(np.searchsorted(msgs.log_ns, later_start_ns, side="left"))
            if k < len(msgs):
                tail = [msgs[i] for i in range(k, len(msgs))]
                if not seen:
                    self._oldest, self._newest = tail[0][0], tail[-1][0]
                for m in tail:
                    seen.setdefault(m, offset)
                self._oldest = min(self._oldest, tail[0][0])
                self._newest = max(self._newest, tail[-1][0])
        return msgs


def place(exc: IngestError, label: str) -> str:
    """Return an error's text without the leading ``"<label>: "`` (the place and the problem)."""
    text = str(exc)
    return text[len(label) + 2:] if text.startswith(label + ": ") else text
