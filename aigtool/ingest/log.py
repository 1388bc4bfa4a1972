"""The shape every log reader has: :class:`LogReader`, :class:`TopicInfo`, and shared helpers.

One module per format (mcapfile, rosbag2, rosbag1, serialcap) subclasses :class:`LogReader`;
:func:`aigtool.ingest.detect.open_log` picks the subclass from the file's first bytes. A reader
opens and indexes the log in its constructor (so that a broken file fails early, with an
:class:`~aigtool.errors.IngestError` naming the file and the place), and yields format-neutral
records (:mod:`aigtool.ingest.records`) from :meth:`LogReader.records` in log-time order.
"""

from __future__ import annotations

import contextlib
import contextvars
import heapq
import sys
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar, TypeVar

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.backwards import count_backwards
from aigtool.ingest.msgtimes import MessageTimes
from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.records import LogDefects, Record

T = TypeVar("T")

RECORD_BLOCK = 8192
"""Records :meth:`LogReader.record_blocks` gathers per list, for readers that yield singly."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a ROS log, or one frame type of a serial capture.

    Attributes
    ----------
    name : str
        Topic name as the log spells it (ROS 1 topics may lack the leading slash), or the
        serial frame type.
    msgtype : str
        Message type, normalised to the ROS 2 spelling ``pkg/msg/Type`` (several types of one
        topic are joined with ``|``); for serial captures the Record type name.
    count : int
        Number of messages (frames) on the topic.
    encoding : str
        ``cdr`` (ROS 2), ``ros1`` or ``serial``; other MCAP encodings as the file names them.
    connections : int
        Number of connections (ROS 1) or channels (MCAP) that carry the topic.
    definition : str
        Where the message definition comes from: ``log`` (embedded), ``built-in`` (rosbags'
        standard types) or ``none`` (cannot be decoded).
    use : str
        What aigtool makes of the topic, e.g. ``Range laser (by topic)``; empty if ignored.
    reason : str
        Why the topic is ignored; empty if it is used.
    """

    name: str
    msgtype: str
    count: int
    encoding: str = ""
    connections: int = 1
    definition: str = ""
    use: str = ""
    reason: str = ""


@dataclass(frozen=True)
class LogSummary:
    """What a log holds, known without decoding its messages (see :class:`LogReader`)."""

    detail: str = ""
    topics: list[TopicInfo] = field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None
    message_count: int = 0


@dataclass
class TopicUsage:
    """What the decoding of one topic produced: records, and messages skipped with reasons."""

    records: int = 0
    skipped: Counter[str] = field(default_factory=Counter)


# Whether a damaged container is refused whole (``--strict``) rather than read up to the damage
# (docs/formats.md, "Damaged logs"). A context variable, so the commands set it around a whole
# build without every layer in between passing it on.
STRICT: contextvars.ContextVar[bool] = contextvars.ContextVar("aigtool_strict_ingest",
                                                              default=False)


@contextlib.contextmanager
def strict_reading(strict: bool = True) -> Iterator[None]:
    """Return a context in which the readers opened refuse any damage (``--strict``)."""
    token = STRICT.set(strict)
    try:
        yield
    finally:
        STRICT.reset(token)


class LogReader(ABC):
    """An open log: what it holds, and its records in log-time order.

    Attributes
    ----------
    format : str
        Short format name: ``mcap``, ``ros2``, ``ros1`` or ``serial``.
    path : Path
        The file or folder the log was opened from.
    detail : str
        One line on the container: storage, compression, indexing, version.
    topics : list of TopicInfo
        Topics (ROS) or frame types (serial), sorted by name.
    start_ns, end_ns : int or None
        Log time of the first and of the last message, int64 ns; None for an empty log.
    duration_s : float
        From the first to the last message, seconds (0 for an empty log).
    message_count : int
        Number of messages (frames) in the log.

    These five, the summary, are read-only properties of :attr:`summary`, which a reader sets
    while it opens the log (:meth:`_set_summary`) or computes on first use
    (:meth:`_summarise`).
    defects : LogDefects
        What the reader noticed and skipped; complete once :meth:`records` has been consumed.
    usage : dict of str to TopicUsage
        Per topic: records produced and messages skipped (with the reason), filled by
        :meth:`records`.
    reorder_window_ns : int or None
        How far behind the newest record one may arrive and still be put in its place
        (:class:`aigtool.ingest.order.RecordOrder`); None: the default window, for logs whose
        messages were recorded as they arrived from several publishers.
    """

    format: ClassVar[str] = ""
    reorder_window_ns: ClassVar[int | None] = None
    gathers_times: ClassVar[bool] = False
    """Whether :meth:`_record_blocks` fills the `times` of :meth:`record_blocks` itself."""

    def __init__(self, path: Path, cfg: Config) -> None:
        self.path = path
        self.cfg = cfg
        self._summary: LogSummary | None = None
        self.defects = LogDefects()
        self.strict = STRICT.get()
        self.usage: dict[str, TopicUsage] = {}
        self._times: MessageTimes | None = None  # the record pass's sink (record_blocks)

    def _set_summary(self, summary: LogSummary) -> None:
        """Set the summary of the log (a reader that learns it while opening the log)."""
        self._summary = summary

    def _summarise(self) -> LogSummary:
        """Return the summary of the log, for a reader that computes it on first use."""
        raise NotImplementedError(f"{type(self).__name__} sets its summary when it opens")

    @property
    def summary(self) -> LogSummary:
        """Return what the log holds: detail, topics, first and last time, message count."""
        if self._summary is None:
            self._summary = self._summarise()
        return self._summary

    @property
    def detail(self) -> str:
        """Return one line on the container: storage, compression, indexing, version."""
        return self.summary.detail

    @property
    def topics(self) -> list[TopicInfo]:
        """Return the topics (ROS) or frame types (serial), sorted by name."""
        return self.summary.topics

    @property
    def start_ns(self) -> int | None:
        """Return the log time of the first message, int64 ns (None for an empty log)."""
        return self.summary.start_ns

    @property
    def end_ns(self) -> int | None:
        """Return the log time of the last message, int64 ns (None for an empty log)."""
        return self.summary.end_ns

    @property
    def message_count(self) -> int:
        """Return the number of messages (frames) in the log."""
        return self.summary.message_count

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last message, seconds (0 for an empty log)."""
        s = self.summary
        if s.start_ns is None or s.end_ns is None:
            return 0.0
        return (s.end_ns - s.start_ns) / 1e9

    @abstractmethod
    def _records(self) -> Iterator[Record]:
        """Yield the records of the log in log-time order (the subclass's work)."""

    @abstractmethod
    def message_times(self) -> Iterator[tuple[str, int]]:
        """Return an iterator over (topic, log time in ns) of every message, in log-time order.

        Nothing is decoded, so this is the cheap pass `aigtool info` uses for rates and gaps.
        """

    def _record_blocks(self) -> Iterator[Sequence[Record]]:
        """Yield the records of :meth:`_records` in lists (a reader may yield tables)."""
        it = self._records()
        while True:
            block = list(islice(it, RECORD_BLOCK))
            if not block:
                return
            yield block

    def records(self) -> Iterator[Record]:
        """Return an iterator over the records of the log, in log-time order.

        Record times (``t_ns``) are the header stamps where the message has one; they may go
        backwards within a topic (within a child frame, on TF topics), which is counted in
        ``defects.time_backwards``. Every call
        reads the log again from the start and resets ``defects.time_backwards`` and
        :attr:`usage`.
        """
        for block in self.record_blocks():
            yield from block

    def record_blocks(self, times: MessageTimes | None = None) -> Iterator[Sequence[Record]]:
        """Return the records of :meth:`records` as an iterator over blocks of them.

        A block is a list of records or a :class:`~aigtool.ingest.table.RecordTable` (the
        ROS readers: the fixed-layout topics as columns, docs/pipeline.md).

        `times`, if given, receives what :meth:`message_times` gives (the log time of every
        message, per topic), gathered in the same pass where the reader can
        (:attr:`gathers_times`), else by a pass of :meth:`message_times` first.
        """
        self.defects.time_backwards = 0
        self.usage = {}
        self._times = times
        if times is not None and not self.gathers_times:
            for topic, t in self.message_times():
                times.add(topic, t)
        last_ns: dict[Any, int] = {}
        backwards = 0
        try:
            for block in self._record_blocks():
                backwards += count_backwards(block, last_ns)
                yield block
        finally:
            self.defects.time_backwards = backwards

    def note(self, text: str) -> None:
        """Add a defect note once (notes are deduplicated, in order of first occurrence)."""
        if text not in self.defects.notes:
            self.defects.notes.append(text)

    def topic_usage(self, topic: str) -> TopicUsage:
        """Return the usage counters of `topic`, creating them on first use."""
        u = self.usage.get(topic)
        if u is None:
            u = self.usage[topic] = TopicUsage()
        return u

    def close(self) -> None:  # noqa: B027 - most readers hold no resource between calls
        """Release what the reader holds open (files, temporary copies)."""

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        count = self._summary.message_count if self._summary is not None else "?"
        return (f"{type(self).__name__}({str(self.path)!r}, format={self.format!r}, "
                f"messages={count})")


# ---------------------------------------------------------------- ordering helpers

@dataclass(frozen=True)
class Run:
    """A batch of items whose log times lie in [start_ns, end_ns], loaded on demand.

    `load` returns the items sorted by time (stable); runs are given sorted by `start_ns`.
    """

    start_ns: int
    end_ns: int
    load: Callable[[], Sequence[Any]]


def merge_runs(runs: Iterable[Run], key: Callable[[Any], int]) -> Iterator[Any]:
    """Return the items of all runs in time order; ties keep run order, then item order.

    Runs whose time ranges overlap (chunks of an MCAP file or ROS 1 bag written out of order)
    are loaded together and merged; a run that overlaps nothing is streamed on its own, so
    memory stays at one run for the usual file.

    Parameters
    ----------
    runs : iterable of Run
        Sorted by ``start_ns``.
    key : callable
        Returns the int64 ns log time of an item.
    """
    for block in merge_run_blocks(runs, key):
        yield from block


def merge_run_blocks(runs: Iterable[Run], key: Callable[[Any], int]) -> Iterator[Sequence[Any]]:
    """Return the items of :func:`merge_runs`, in the same order, as lists (one per cluster)."""
    cluster: list[Run] = []
    cluster_end = 0
    for run in runs:
        # A run that starts at the time the cluster ends only touches it: all of the cluster's
        # items come first anyway (ties keep run order), so no merge is needed.
        if cluster and run.start_ns >= cluster_end:
            yield _merge_cluster(cluster, key)
            cluster = []
        if not cluster:
            cluster_end = run.end_ns
        cluster.append(run)
        cluster_end = max(cluster_end, run.end_ns)
    if cluster:
        yield _merge_cluster(cluster, key)


def _merge_cluster(cluster: list[Run], key: Callable[[Any], int]) -> Sequence[Any]:
    if len(cluster) == 1:
        return cluster[0].load()
    loads = [r.load() for r in cluster]
    if all(isinstance(x, RawBatch) for x in loads):
        return RawBatch.merged(loads)  # the order heapq.merge gives, on arrays
    # heapq.merge is stable: on equal keys the earlier iterable wins.
    return list(heapq.merge(*loads, key=key))


def sort_by_time(items: list[T], key: Callable[[T], int], times: list[int] | None = None
                 ) -> list[T]:
    """Return `items` sorted by `key` (stable), without sorting when already in order.

    `times`, if given, are the keys of the items (``[key(x) for x in items]``).
    """
    if times is None:
        times = [key(x) for x in items]
    # Sorting sorted ints is one linear pass in timsort; items are only moved when needed.
    if times == sorted(times):
        return items
    return sorted(items, key=key)


def zstd_decompress(data: bytes) -> bytes:
    """Return the decompressed content of zstd data (one or more frames, any frame header).

    Uses the zstd module rosbags depends on (``compression.zstd`` from Python 3.14, the
    ``backports.zstd`` package before); its errors propagate for the caller to wrap.
    """
    if sys.version_info >= (3, 14):
        from compression import zstd  # type: ignore[import-not-found]
    else:
        from backports import zstd
    out: bytes = zstd.decompress(data)
    return out


_ZSTD_CONTEXT: Any = None


def _zstd_context() -> Any:
    """Return a reusable ``zstandard`` decompressor, or False without ``zstandard``."""
    global _ZSTD_CONTEXT
    if _ZSTD_CONTEXT is None:
        try:
            import zstandard

            _ZSTD_CONTEXT = zstandard.ZstdDecompressor()
        except ImportError:
            _ZSTD_CONTEXT = False
    return _ZSTD_CONTEXT


def zstd_decompress_frame(data: bytes) -> bytes:
    """Return the content of one small zstd frame (a rosbag2 message), fast.

    A reusable ``zstandard`` context is ~8x faster per message than a fresh decompressor (the
    sqlite3 bags with message compression hold one frame per message); frames without a
    content size, or without ``zstandard`` installed, go through :func:`zstd_decompress`.
    """
    ctx = _zstd_context()
    if ctx:
        try:
            out: bytes = ctx.decompress(data)
            return out
        except Exception:  # noqa: BLE001 - e.g. no content size in the frame header
            pass
    return zstd_decompress(data)


def _zstd_chunk(data: bytes, size: int) -> bytes:
    """Return the content of a zstd chunk whose header says `size` bytes.

    A chunk of one frame (the usual) goes through the reusable ``zstandard`` context in one
    call, bounded by `size` (~35 % faster than :func:`zstd_decompress`, whose frame loop is
    Python); anything else (several frames, another size, data it rejects, an older
    ``zstandard``) through :func:`zstd_decompress`, whose result and errors are the reference.
    """
    ctx = _zstd_context()
    if ctx and size:
        try:
            out: bytes = ctx.decompress(data, max_output_size=size, allow_extra_data=False)
            if len(out) == size:
                return out
        except Exception:  # noqa: BLE001 - the reference decoder decides
            pass
    return zstd_decompress(data)


def _lz4_decompress(data: bytes) -> bytes:
    import lz4.frame

    out: bytes = lz4.frame.decompress(data)
    return out


def _bz2_decompress(data: bytes) -> bytes:
    import bz2

    return bz2.decompress(data)


_CHUNK_CODECS: dict[str, Callable[[bytes], bytes]] = {
    "zstd": zstd_decompress, "bz2": _bz2_decompress, "lz4": _lz4_decompress}


def decompress_chunk(label: str, offset: int, compression: str, data: bytes, size: int, *,
                     raw: str, codecs: Sequence[str]) -> bytes:
    """Return the content of a compressed chunk (MCAP, ROS 1), checked against its header.

    Parameters
    ----------
    label, offset
        The file and the chunk's byte offset, for error messages.
    compression : str
        The chunk's compression as the file names it.
    data : bytes
        The chunk's stored bytes.
    size : int
        The decompressed size the chunk header gives.
    raw : str
        The name the format uses for "not compressed" (``""`` in MCAP, ``"none"`` in ROS 1).
    codecs : sequence of str
        The compressions the format allows (of zstd, bz2, lz4).

    Raises
    ------
    IngestError
        Unsupported compression, data the codec rejects, or a size other than the header's.
    """
    where = f"{label}: chunk at {fmt_offset(offset)}"
    if compression == raw:
        out = data
    elif compression in codecs:
        try:
            out = (_zstd_chunk(data, size) if compression == "zstd" else
                   _CHUNK_CODECS[compression](data))
        except Exception as exc:  # noqa: BLE001 - each codec raises its own types on bad data
            raise IngestError(f"{where}: bad {compression} data: "
                              f"{' '.join(str(exc).split()) or type(exc).__name__}") from None
    else:
        names = [*codecs, raw or "none"]
        raise IngestError(f"{where}: unsupported compression {compression!r} (expected "
                          f"{', '.join(names[:-1])} or {names[-1]})")
    if len(out) != size:
        raise IngestError(f"{where}: decompressed to {len(out):,} bytes, its header says "
                          f"{size:,}")
    return out


def fmt_offset(offset: int) -> str:
    """Return a byte offset as the error messages spell it: ``byte 3,088``."""
    return f"byte {offset:,}"
