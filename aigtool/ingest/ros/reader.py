"""The shared part of the ROS log readers: connections, their decoders, :class:`RosLogReader`.

Each connection gets the hand-written decoder of its type (:mod:`aigtool.ingest.ros.fast`)
when the log's definition of it is the standard one, else rosbags' deserialiser
(:mod:`aigtool.ingest.ros.generic`); :class:`RosLogReader` turns a reader's raw message stream
into records, a block at a time.
"""

from __future__ import annotations

from abc import abstractmethod
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from itertools import islice
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.config import Config
from aigtool.ingest.log import LogReader, LogSummary, TopicInfo
from aigtool.ingest.msgtimes import MessageTimes
from aigtool.ingest.rawbatch import RawBatch, as_batch
from aigtool.ingest.records import Record
from aigtool.ingest.ros.classify import Usage, classify, topic_role
from aigtool.ingest.ros.fast import BATCH_MIN, BatchDecoder, fast_decoder, little_endian_or
from aigtool.ingest.ros.generic import record_from_object
from aigtool.ingest.ros.names import FAST_TYPES
from aigtool.ingest.ros.typestore import Resolved, TypeResolver, builtin_store, one_line
from aigtool.ingest.ros.wire import Decoder
from aigtool.ingest.table import RecordTable

BLOCK_MESSAGES = 8192
"""Raw messages a ROS reader decodes together (see :class:`BatchDecoder`)."""


@dataclass(frozen=True)
class RosConnection:
    """One connection (ROS 1) or channel (MCAP) or topic row (rosbag2 sqlite3).

    Attributes
    ----------
    key : int
        The id the reader's raw message stream uses for it (unique within one log).
    topic, msgtype : str
        Topic and normalised type name.
    encoding : str
        ``cdr`` or ``ros1``; anything else is listed and ignored.
    definition, definition_format : str
        Definition text as stored in the log (``ros2msg``, ``ros2idl``, ``ros1msg``) or empty.
    digest : str
        ROS 1 md5sum or ROS 2 type hash, if the log has one.
    count : int
        Number of messages.
    """

    key: int
    topic: str
    msgtype: str
    encoding: str
    definition: str = ""
    definition_format: str = ""
    digest: str = ""
    count: int = 0


def make_decoder(conn: RosConnection, cfg: Config,
                 resolver: TypeResolver) -> tuple[Decoder | None, Usage, Resolved | None]:
    """Return the decoder of a connection, its usage, and how its type was resolved.

    The decoder is None when the topic is ignored; `usage.reason` then says why.
    """
    dec, _batch, usage, resolved = make_decoders(conn, cfg, resolver)
    return dec, usage, resolved


def make_decoders(conn: RosConnection, cfg: Config, resolver: TypeResolver
                  ) -> tuple[Decoder | None, BatchDecoder | None, Usage, Resolved | None]:
    """Return what :func:`make_decoder` does, and the connection's :class:`BatchDecoder`.

    The batch decoder is None unless the type has a fixed-layout fast decoder (JointState,
    WrenchStamped, Range, Imu) and the log's definition of it is the standard one.
    """
    usage = classify(conn.topic, conn.msgtype, cfg)
    if not usage.record:
        return None, None, usage, None
    if conn.encoding not in ("cdr", "ros1"):
        return None, None, Usage("", reason=f"message encoding {conn.encoding!r} is not CDR "
                                                "or ROS 1"), None
    cdr = conn.encoding == "cdr"
    resolved = resolver.resolve(conn.msgtype, conn.definition, conn.definition_format,
                                conn.digest if not cdr else "")
    if not resolved.decodable:
        return None, None, Usage("", reason=f"cannot decode: {resolved.problem}"), resolved

    role = topic_role(conn.topic, conn.msgtype, cfg)
    msgtype, topic = conn.msgtype, conn.topic

    def generic(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        store = resolved.store  # built on first use
        msg = store.deserialize_cdr(buf, msgtype) if cdr else store.deserialize_ros1(buf, msgtype)
        return record_from_object(msgtype, msg, topic, log_ns, leg=role.leg,
                                  sensor=role.sensor, static=role.static,
                                  last_echo=role.last_echo)

    if not resolved.standard or msgtype not in FAST_TYPES:
        return generic, None, usage, resolved
    fast, batch = fast_decoder(msgtype, topic, role, cdr)
    return (little_endian_or(fast, generic) if cdr else fast), batch, usage, resolved


class RosLogReader(LogReader):
    """The shared part of the ROS readers: connections -> topics, raw messages -> records.

    A subclass fills :attr:`connections` in its constructor, calls :meth:`_finish_open` with
    the detail, the times and the message count, and implements :meth:`_raw` (log time,
    connection key, bytes) in log-time order.
    """

    ros_version: int = 2
    gathers_times = True

    def __init__(self, path: Any, cfg: Config) -> None:
        super().__init__(path, cfg)
        self.connections: list[RosConnection] = []
        self._resolver: TypeResolver | None = None

    @abstractmethod
    def _raw(self) -> Iterator[tuple[int, int, bytes]]:
        """Yield (log time ns, connection key, serialised message) in log-time order."""

    def _raw_blocks(self) -> Iterator[Sequence[tuple[int, int, bytes]]]:
        """Yield the messages of :meth:`_raw`, in the same order, in lists."""
        raw = self._raw()
        while True:
            block = list(islice(raw, BLOCK_MESSAGES))
            if not block:
                return
            yield block

    def _resolver_for(self) -> TypeResolver:
        if self._resolver is None:
            self._resolver = TypeResolver(self.ros_version)
        return self._resolver

    def _finish_open(self, detail: str, start_ns: int | None, end_ns: int | None,
                     message_count: int, extra_topics: Sequence[tuple[str, str]] = ()) -> None:
        """Set the summary: the topics from the connections (plus empty topics that other
        metadata lists, `extra_topics`), and what the subclass found while opening the log."""
        by_topic: dict[str, list[RosConnection]] = {}
        for c in self.connections:
            by_topic.setdefault(c.topic, []).append(c)
        infos: list[TopicInfo] = []
        resolver = self._resolver_for()
        for topic, conns in by_topic.items():
            types = sorted({c.msgtype for c in conns})
            encodings = sorted({c.encoding for c in conns})
            uses, reasons, sources = [], [], []
            for c in conns:
                _dec, usage, resolved = make_decoder(c, self.cfg, resolver)
                uses.append(usage.text)
                if resolved is not None:
                    sources.append(resolved.source)
                    reasons.append(usage.reason)
                elif c.definition.strip():
                    sources.append("log")
                    reasons.append(usage.reason)
                elif c.msgtype in builtin_store(self.ros_version).fielddefs:
                    sources.append("built-in")
                    reasons.append(usage.reason)
                else:
                    sources.append("none")
                    reasons.append(f"{usage.reason}; no message definition in the log and not "
                                   "a standard type: cannot be decoded")
            use = next((u for u in uses if u), "")
            reason = "" if use else next((r for r in reasons if r), "")
            src = next((s for s in ("log", "built-in", "none") if s in sources), "")
            infos.append(TopicInfo(topic, "|".join(types), sum(c.count for c in conns),
                                   "|".join(encodings), len(conns), src, use, reason))
        known = set(by_topic)
        for topic, msgtype in extra_topics:
            if topic in known:
                continue
            known.add(topic)
            usage = classify(topic, msgtype, self.cfg)
            infos.append(TopicInfo(topic, msgtype, 0, "cdr", 0, "", usage.text, usage.reason))
        self._set_summary(LogSummary(detail, sorted(infos, key=lambda ti: ti.name), start_ns,
                                     end_ns, message_count))

    def message_times(self) -> Iterator[tuple[str, int]]:
        """Return an iterator over (topic, log time ns) of every message, in log-time order."""
        topic_of = {c.key: c.topic for c in self.connections}
        for log_ns, key, _data in self._raw():
            yield topic_of.get(key, "?"), log_ns

    def _records(self) -> Iterator[Record]:
        for block in self._record_blocks():
            yield from block

    def _record_blocks(self) -> Iterator[Sequence[Record]]:
        # The raw messages are taken a block at a time; in a block the messages of each
        # connection that has a BatchDecoder go through it together (into Rows, one array per
        # field), the others (and the messages it leaves) one by one. The records keep the
        # message order: each part's records come with their messages' places in the block,
        # and one stable sort by place gives the block's table (ingest/table.py).
        decoders, batches, topic_of = self._decoders()
        state = _PassState(decoders, batches)
        sink = self._times
        every_topic = {c.key: c.topic for c in self.connections}
        try:
            for block in self._raw_blocks():
                raw = as_batch(block)
                n = len(raw)
                if n == 0:
                    continue
                if sink is not None:
                    _gather_times(raw.log_ns, raw.key, every_topic, sink)
                if n < BATCH_MIN:  # too few to group: as one part per message
                    parts: Any = [np.array([i], dtype=np.int64) for i in range(n)]
                else:
                    keys = raw.key
                    order = np.argsort(keys, kind="stable")
                    parts = np.split(order, np.flatnonzero(np.diff(keys[order])) + 1)
                places: list[Any] = []
                records: list[Sequence[Record]] = []
                for where in parts:
                    state.decode(int(raw.key[where[0]]), where, raw, places, records)
                state.done += n
                if not places:
                    yield RecordTable([])
                    continue
                at = np.concatenate(places) if len(places) > 1 else np.asarray(places[0])
                yield RecordTable(records).take(np.argsort(at, kind="stable"))
        finally:
            self._account(topic_of, state.made, state.skipped, state.failures)

    def _decoders(self) -> tuple[dict[int, Decoder], dict[int, BatchDecoder], dict[int, str]]:
        """Return the decoder, the batch decoder and the topic of each decoded connection."""
        resolver = self._resolver_for()
        decoders: dict[int, Decoder] = {}
        batches: dict[int, BatchDecoder] = {}
        topic_of: dict[int, str] = {}
        for c in self.connections:
            dec, batch, _usage, _resolved = make_decoders(c, self.cfg, resolver)
            if dec is not None:
                decoders[c.key] = dec
                topic_of[c.key] = c.topic
                if batch is not None:
                    batches[c.key] = batch
        return decoders, batches, topic_of

    def _account(self, topic_of: dict[int, str], made: Counter[int],
                 skipped: dict[int, Counter[str]],
                 failures: dict[int, tuple[int, int, int, str, int]]) -> None:
        """Add what a pass made and skipped to :attr:`usage`, and a note per failing topic."""
        for key, topic in topic_of.items():
            if made[key] or skipped[key]:
                usage = self.topic_usage(topic)
                usage.records += made[key]
                usage.skipped.update(skipped[key])
        for key, (count, i, log_ns, text, _at) in sorted(failures.items(),
                                                          key=lambda kv: kv[1][4]):
            self.note(f"{count} message(s) on {topic_of[key]} could not be decoded (first: "
                      f"message {i} at log time {log_ns} ns: {text})")


class _PassState:
    """What one pass of :meth:`RosLogReader._record_blocks` counts, and its part decoder."""

    def __init__(self, decoders: dict[int, Decoder], batches: dict[int, BatchDecoder]) -> None:
        self.decoders = decoders
        self.batches = batches
        self.made: Counter[int] = Counter()  # messages that gave records, per connection
        self.skipped: dict[int, Counter[str]] = {k: Counter() for k in decoders}
        # per connection: (failures, index of the first on its connection, its log time, its
        # text, its index in the log)
        self.failures: dict[int, tuple[int, int, int, str, int]] = {}
        self.seen: Counter[int] = Counter()  # messages taken so far, per connection
        self.done = 0  # messages of the blocks before this one

    def decode(self, key: int, where: NDArray[np.int64], raw: RawBatch, places: list[Any],
               records: list[Sequence[Record]]) -> None:
        """Decode the messages at `where` (one connection's) of a block.

        Their records go to `records` as parts (Rows of the batch decoder, a list of the
        one-by-one decoder's records), each record's message place in the block to `places`
        (one array or list per part).
        """
        dec = self.decoders.get(key)
        if dec is None:
            return
        first = self.seen[key]
        self.seen[key] += len(where)
        batch = self.batches.get(key)
        left: Any = range(len(where))
        if batch is not None and len(where) >= BATCH_MIN:
            taken, got = batch(raw, where)
            if got:
                at = where[taken]
                start = 0
                for rows in got:
                    places.append(at[start:start + len(rows)])
                    records.append(rows)
                    start += len(rows)
                self.made[key] += start
                if start == len(where):
                    return
                rest = np.ones(len(where), dtype=np.bool_)
                rest[taken] = False
                left = np.flatnonzero(rest).tolist()
        one_place: list[int] = []
        singles: list[Record] = []
        spots = where.tolist()
        buf, starts, lengths, log_all = raw.buf, raw.start, raw.length, raw.log_ns
        for j in left:
            i = spots[j]
            s = int(starts[i])
            log_ns, data = int(log_all[i]), buf[s:s + int(lengths[i])]
            try:
                res = dec(data, log_ns)
            except Exception as exc:  # noqa: BLE001 - a bad message is a defect
                res = "undecodable"
                fail = self.failures.get(key)
                self.failures[key] = (fail[0] + 1, *fail[1:]) if fail else (
                    1, first + j, log_ns, one_line(exc), self.done + i)
            if res.__class__ is str:
                self.skipped[key][res] += 1  # type: ignore[index]
                continue
            self.made[key] += 1
            if res.__class__ is tuple or res.__class__ is list:
                one_place.extend([i] * len(res))  # type: ignore[arg-type]
                singles.extend(res)  # type: ignore[arg-type]
            else:
                one_place.append(i)
                singles.append(res)  # type: ignore[arg-type]
        if one_place:
            places.append(one_place)
            records.append(singles)


def _gather_times(t: NDArray[np.int64], k: NDArray[np.int64], topic_of: dict[int, str],
                  sink: MessageTimes) -> None:
    """Add the log times of a block's messages to `sink`, per topic (what message_times gives)."""
    order = np.argsort(k, kind="stable")
    cuts = np.flatnonzero(np.diff(k[order])) + 1
    by_topic: dict[str, list[Any]] = {}
    for part in np.split(order, cuts):
        by_topic.setdefault(topic_of.get(int(k[part[0]]), "?"), []).append(part)
    # topics in order of their first message in the block; a topic of several connections
    # keeps its messages in log order
    for topic, parts in sorted(by_topic.items(), key=lambda kv: min(int(p[0]) for p in kv[1])):
        idx = parts[0] if len(parts) == 1 else np.sort(np.concatenate(parts))
        sink.extend(topic, t[idx])
