"""Records as columns: many rows of one topic in arrays, and a table of them in any order.

A reader's batch decoder (:class:`aigtool.ingest.ros.fast.BatchDecoder`) reads the messages of a
fixed-layout topic (JointState, WrenchStamped, Range, Imu) as one array per field; the
:class:`Rows` classes keep those arrays and make the record of a row only when one is asked
for, so that the consumers that understand them (the order, the stamps-going-backwards count,
the record account, the pose plan, the pipeline's split) never make a Python object per record
(docs/pipeline.md, "Records as columns").

A :class:`RecordTable` is a sequence of records held as (part, row) pairs over parts that are
:class:`Rows` or plain lists of records: a block of a reader, a whole log, the log in apply
order, or a slice of it. Indexing it gives the very record the one-by-one decoder gives (same
type, same fields, the same read-only rows), so any consumer of a sequence of records can take
it as it is.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, ClassVar, overload

import numpy as np
from numpy.typing import NDArray

from aigtool.ingest.records import (
    KIND_RANKS,
    FootForce,
    Imu,
    JointState,
    Range,
    Record,
)

__all__ = ["FootRows", "ImuRows", "JointRows", "RangeRows", "RecordTable", "Rows",
           "gathered", "kind_ranks", "of_kinds", "record_times"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class Rows(Sequence[Record]):
    """Records of one topic and one layout, one array per field (a row per record).

    Attributes
    ----------
    t : ndarray of int64
        The record times.
    source : str
        The topic.
    rank : int
        The kind's tie-break rank (:func:`aigtool.ingest.records.kind_order`).
    """

    rank: ClassVar[int] = -1

    def __init__(self, t: I64, source: str) -> None:
        self.t = t
        self.source = source

    def __len__(self) -> int:
        return len(self.t)

    @overload
    def __getitem__(self, i: int) -> Record: ...

    @overload
    def __getitem__(self, i: slice) -> list[Record]: ...

    def __getitem__(self, i: int | slice) -> Record | list[Record]:
        if isinstance(i, slice):
            return [self.record(j) for j in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        return self.record(i)

    @abstractmethod
    def record(self, i: int) -> Record:
        """Return the record of row `i` (0 <= i < len)."""


class FootRows(Rows):
    """FootForce records of one leg: force (n, 3), read-only."""

    rank = KIND_RANKS[FootForce]

    def __init__(self, t: I64, leg: str, force: F64, source: str) -> None:
        super().__init__(t, source)
        self.leg = leg
        self.force = force

    def record(self, i: int) -> Record:
        """Return the FootForce of row `i`."""
        return FootForce(int(self.t[i]), self.leg, self.force[i], self.source)


class JointRows(Rows):
    """JointState records of one names tuple: position (n, len(names)), read-only."""

    rank = KIND_RANKS[JointState]

    def __init__(self, t: I64, names: tuple[str, ...], position: F64, source: str) -> None:
        super().__init__(t, source)
        self.names = names
        self.position = position

    def record(self, i: int) -> Record:
        """Return the JointState of row `i`."""
        return JointState(int(self.t[i]), self.names, self.position[i], self.source)


class RangeRows(Rows):
    """Range records of one sensor and frame: fov, min, max, range as float32 (n, 4)."""

    rank = KIND_RANKS[Range]

    def __init__(self, t: I64, sensor: str, frame_id: str, values: NDArray[np.float32],
                 source: str) -> None:
        super().__init__(t, source)
        self.sensor = sensor
        self.frame_id = frame_id
        self.values = values

    def record(self, i: int) -> Record:
        """Return the Range of row `i` (its floats as the one-by-one decoder gives them)."""
        fov, rmin, rmax, rng = self.values[i].tolist()
        return Range(int(self.t[i]), self.sensor, self.frame_id, rng, rmin, rmax, fov,
                     self.source)


class ImuRows(Rows):
    """Imu records of one frame: gyro and accel (n, 3), orientations (n, 4) or none, read-only.

    `no_quat` marks the rows without an orientation (a ROS message whose covariance[0] is
    -1); without `quat` no row has one (the serial line's IMU frames).
    """

    rank = KIND_RANKS[Imu]

    def __init__(self, t: I64, frame_id: str, gyro: F64, accel: F64, source: str,
                 quat: F64 | None = None, no_quat: NDArray[np.bool_] | None = None) -> None:
        super().__init__(t, source)
        self.frame_id = frame_id
        self.gyro = gyro
        self.accel = accel
        self.quat = quat
        self.no_quat = no_quat

    def record(self, i: int) -> Record:
        """Return the Imu of row `i`."""
        quat = None if self.quat is None or (self.no_quat is not None and self.no_quat[i]) \
            else self.quat[i]
        return Imu(int(self.t[i]), self.frame_id, quat, self.gyro[i], self.accel[i],
                   self.source)


class _Parts:
    """The parts of one or more tables, with per-part arrays made once (shared by slices)."""

    def __init__(self, parts: list[Sequence[Record]]) -> None:
        self.parts = parts
        self.lens = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts))
        self.starts = np.zeros(len(parts), dtype=np.int64)
        if len(parts) > 1:
            np.cumsum(self.lens[:-1], out=self.starts[1:])
        self._t: I64 | None = None
        self._rank: NDArray[np.int8] | None = None

    def t(self) -> I64:
        """Return the time of every row of every part, parts one after another."""
        if self._t is None:
            pieces = [p.t if isinstance(p, Rows) else
                      np.fromiter((r.t_ns for r in p), dtype=np.int64, count=len(p))
                      for p in self.parts]
            self._t = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.int64)
        return self._t

    def rank(self) -> NDArray[np.int8]:
        """Return the kind rank of every row of every part, parts one after another."""
        if self._rank is None:
            order = KIND_RANKS
            pieces = [np.full(len(p), p.rank, dtype=np.int8) if isinstance(p, Rows) else
                      np.fromiter((order[type(r)] for r in p), dtype=np.int8, count=len(p))
                      for p in self.parts]
            self._rank = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.int8)
        return self._rank


class RecordTable(Sequence[Record]):
    """A sequence of records held as (part, row) pairs over :class:`Rows` and record lists.

    Parameters
    ----------
    parts : list of sequences of records
        :class:`Rows`, or lists of records.
    part, row : ndarray of int64, optional
        The part and the row of each record, in the table's order; default every row of every
        part, parts one after another.
    """

    def __init__(self, parts: list[Sequence[Record]] | _Parts, part: I64 | None = None,
                 row: I64 | None = None) -> None:
        self._p = parts if isinstance(parts, _Parts) else _Parts(parts)
        if part is None or row is None:
            lens = self._p.lens
            part = np.repeat(np.arange(len(lens), dtype=np.int64), lens)
            row = np.arange(len(part), dtype=np.int64) - self._p.starts[part]
        self.part = part
        self.row = row

    @property
    def parts(self) -> list[Sequence[Record]]:
        """Return the parts the table's records come from."""
        return self._p.parts

    @classmethod
    def concat(cls, tables: Sequence[RecordTable]) -> RecordTable:
        """Return the records of `tables`, one table after another, as one table."""
        parts: list[Sequence[Record]] = []
        part_ids, rows = [], []
        for tab in tables:
            part_ids.append(tab.part + len(parts))
            rows.append(tab.row)
            parts.extend(tab.parts)
        if not tables:
            return cls([])
        return cls(parts, np.concatenate(part_ids), np.concatenate(rows))

    def __len__(self) -> int:
        return len(self.part)

    @overload
    def __getitem__(self, i: int) -> Record: ...

    @overload
    def __getitem__(self, i: slice) -> RecordTable: ...

    def __getitem__(self, i: int | slice) -> Record | RecordTable:
        if isinstance(i, slice):
            return RecordTable(self._p, self.part[i], self.row[i])
        return self._p.parts[int(self.part[i])][int(self.row[i])]

    def __iter__(self) -> Iterator[Record]:
        parts = self._p.parts
        for p, r in zip(self.part.tolist(), self.row.tolist(), strict=True):
            yield parts[p][r]

    def take(self, order: I64) -> RecordTable:
        """Return the records at positions `order` (an index array), as a table."""
        return RecordTable(self._p, self.part[order], self.row[order])

    def flat(self) -> I64:
        """Return each record's index in the parts one after another."""
        return self._p.starts[self.part] + self.row

    def t_ns(self) -> I64:
        """Return the record times (int64), in the table's order."""
        return self._p.t()[self.flat()]

    def ranks(self) -> NDArray[np.int8]:
        """Return the kind ranks of the records, in the table's order."""
        return self._p.rank()[self.flat()]

    def groups(self, idx: I64) -> list[tuple[Sequence[Record], I64, I64]]:
        """Return the records at positions `idx` by part: (part, positions, rows), each.

        The positions of a group are a subset of `idx` in its order; the groups come in the
        order of their parts.
        """
        if not len(idx):
            return []
        p = self.part[idx]
        order = np.argsort(p, kind="stable")
        ps = p[order]
        cuts = np.flatnonzero(ps[1:] != ps[:-1]) + 1
        out = []
        parts = self._p.parts
        for sel in np.split(order, cuts):
            at = idx[sel]
            out.append((parts[int(p[sel[0]])], at, self.row[at]))
        return out

    def sources(self) -> dict[str, int]:
        """Return how many records of the table each source (topic) gave."""
        parts = self._p.parts
        counts = np.bincount(self.part, minlength=len(parts)).tolist()
        out: dict[str, int] = {}
        for p, n in zip(parts, counts, strict=True):
            if n and isinstance(p, Rows):
                out[p.source] = out.get(p.source, 0) + n
        plain = [i for i, p in enumerate(parts) if not isinstance(p, Rows)]
        if plain:
            sel = np.flatnonzero(np.isin(self.part, plain))
            for p, r in zip(self.part[sel].tolist(), self.row[sel].tolist(), strict=True):
                s = parts[p][r].source
                out[s] = out.get(s, 0) + 1
        return out


def kind_ranks(records: Sequence[Record]) -> NDArray[np.int8]:
    """Return the kind rank of every record (a table's without making its records)."""
    if isinstance(records, RecordTable):
        return records.ranks()
    order = KIND_RANKS
    return np.fromiter((order[type(r)] for r in records), dtype=np.int8, count=len(records))


def record_times(records: Sequence[Record]) -> I64:
    """Return the time of every record, int64 (a table's without making its records).

    Raises
    ------
    OverflowError
        A time beyond int64 (a plain list only: a table's times are int64 already).
    """
    if isinstance(records, RecordTable):
        return records.t_ns()
    return np.fromiter((r.t_ns for r in records), dtype=np.int64, count=len(records))


def of_kinds(records: Sequence[Record], *kinds: type) -> Iterator[tuple[int, Any]]:
    """Return (position, record) of each record of one of `kinds` (types), in order.

    A table makes only those records; a list is walked.
    """
    if isinstance(records, RecordTable):
        ranks = np.array([KIND_RANKS[k] for k in kinds], dtype=np.int8)
        at = np.flatnonzero(np.isin(records.ranks(), ranks)).tolist()
        parts, part, row = records.parts, records.part, records.row
        return ((i, parts[int(part[i])][int(row[i])]) for i in at)
    return ((i, r) for i, r in enumerate(records) if type(r) in kinds)


def gathered(blocks: Iterable[Sequence[Record]]) -> Sequence[Record]:
    """Return the records of `blocks` one after another: a table if any block is one.

    Lists alone (a reader that yields records singly) give one list, as before.
    """
    tables: list[RecordTable] = []
    plain: list[Record] = []
    any_table = False
    for block in blocks:
        if isinstance(block, RecordTable):
            if plain:
                tables.append(RecordTable([plain]))
                plain = []
            tables.append(block)
            any_table = True
        else:
            plain.extend(block)
    if not any_table:
        return plain
    if plain:
        tables.append(RecordTable([plain]))
    return RecordTable.concat(tables)
