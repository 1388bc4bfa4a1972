"""Raw messages as columns: where each message lies in one buffer, its log time and its channel.

A chunk of an MCAP file or of a ROS 1 bag is decompressed into one ``bytes`` object; its
messages are slices of it. :class:`RawBatch` keeps the buffer whole and the messages as four
int64 arrays (start and length of the message data in the buffer, log time, connection key),
so that reading a chunk makes no Python tuple and no ``bytes`` object per message; the batch
decoders (:class:`aigtool.ingest.ros.fast.BatchDecoder`) read the fixed-layout messages
straight out of the buffer, and only the messages decoded one by one are sliced out
(docs/performance.md, "Reading: messages as offsets").

Iterating a batch gives the ``(log time ns, key, data)`` tuples the readers gave before, in
the same order.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

I64 = NDArray[np.int64]

__all__ = ["RawBatch", "as_batch", "gaps_between", "windows"]


def windows(buf: bytes, size: int) -> NDArray[np.uint8]:
    """Return every `size`-byte window of `buf` as a read-only (len - size + 1, size) view.

    What :func:`numpy.lib.stride_tricks.sliding_window_view` gives, made directly (its checks
    cost ~0.1 ms a call, and a chunk's batch decoders make hundreds of calls). Indexing it
    with message starts copies those messages' bytes out as rows.
    """
    n = max(len(buf) - size + 1, 0)
    return np.ndarray((n, size), dtype=np.uint8, buffer=buf, strides=(1, 1))


def gaps_between(first: int, starts: I64, ends: I64, n: int) -> list[tuple[int, int]] | None:
    """Return the stretches of a chunk between its hinted messages, or None if two overlap.

    The hinted messages lie at ``[starts[i], ends[i])`` (in order) in a chunk of `n` bytes whose
    walk starts at `first`; the stretches before the first, between them and after the last
    are what the reader still walks record by record (docs/pipeline.md, "Raw messages as
    offsets"). A hinted message that overruns the next hint leaves the whole chunk to the walk.
    """
    if len(starts) > 1 and bool((ends[:-1] > starts[1:]).any()):
        return None
    gap_from = np.concatenate([[first], ends])
    gap_to = np.concatenate([starts, [n]])
    keep = np.flatnonzero(gap_from < gap_to)
    return list(zip(gap_from[keep].tolist(), gap_to[keep].tolist(), strict=True))


class RawBatch:
    """Messages held as offsets into one buffer, with their log times and keys.

    Parameters
    ----------
    buf : bytes
        The bytes the messages lie in (a decompressed chunk, or several joined).
    start, length : ndarray of int64
        Where each message's data starts in `buf`, and its size in bytes.
    log_ns : ndarray of int64
        The log time of each message.
    key : ndarray of int64
        The channel id (MCAP) or connection id (ROS 1) of each message.
    """

    __slots__ = ("buf", "key", "length", "log_ns", "start")

    def __init__(self, buf: bytes, start: I64, length: I64, log_ns: I64, key: I64) -> None:
        self.buf = buf
        self.start = start
        self.length = length
        self.log_ns = log_ns
        self.key = key

    @classmethod
    def empty(cls) -> RawBatch:
        """Return a batch without messages."""
        z = np.zeros(0, dtype=np.int64)
        return cls(b"", z, z, z, z)

    @classmethod
    def from_messages(cls, msgs: Sequence[tuple[int, int, bytes]]) -> RawBatch:
        """Return the batch of ``(log time ns, key, data)`` messages (their data joined)."""
        if not msgs:
            return cls.empty()
        log_ns, key, datas = zip(*msgs, strict=True)
        length = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        start = np.zeros(len(datas), dtype=np.int64)
        np.cumsum(length[:-1], out=start[1:])
        return cls(b"".join(datas), start, length, np.array(log_ns, dtype=np.int64),
                   np.array(key, dtype=np.int64))

    @classmethod
    def concat(cls, batches: Sequence[RawBatch]) -> RawBatch:
        """Return the messages of `batches` one batch after another (their buffers joined)."""
        if len(batches) == 1:
            return batches[0]
        if not batches:
            return cls.empty()
        shift = np.cumsum([0] + [len(b.buf) for b in batches[:-1]])
        return cls(b"".join(b.buf for b in batches),
                   np.concatenate([b.start + s for b, s in zip(batches, shift.tolist(),
                                                               strict=True)]),
                   np.concatenate([b.length for b in batches]),
                   np.concatenate([b.log_ns for b in batches]),
                   np.concatenate([b.key for b in batches]))

    @classmethod
    def merged(cls, batches: Sequence[RawBatch]) -> RawBatch:
        """Return the messages of time-sorted `batches` in time order; ties keep batch order.

        What :func:`heapq.merge` gives of them: one stable sort of the batches joined.
        """
        joined = cls.concat(batches)
        return joined.sorted_by_time()

    def sorted_by_time(self) -> RawBatch:
        """Return the messages in log-time order (stable); the batch itself if already so."""
        t = self.log_ns
        if len(t) < 2 or bool((t[1:] >= t[:-1]).all()):
            return self
        return self.take(np.argsort(t, kind="stable"))

    def take(self, idx: I64) -> RawBatch:
        """Return the messages at positions `idx` (an index or boolean array), same buffer."""
        return RawBatch(self.buf, self.start[idx], self.length[idx], self.log_ns[idx],
                        self.key[idx])

    def __len__(self) -> int:
        return len(self.start)

    def data(self, i: int) -> bytes:
        """Return the data of message `i` (a new bytes object)."""
        s = int(self.start[i])
        return self.buf[s:s + int(self.length[i])]

    def rows(self, idx: I64, size: int) -> NDArray[np.uint8]:
        """Return the bytes of the messages at `idx` (each `size` long) as an (n, size) copy."""
        if not len(idx) or size == 0:
            return np.zeros((len(idx), size), dtype=np.uint8)
        return windows(self.buf, size)[self.start[idx]]

    def __getitem__(self, i: int) -> tuple[int, int, bytes]:
        return int(self.log_ns[i]), int(self.key[i]), self.data(i)

    def __iter__(self) -> Iterator[tuple[int, int, bytes]]:
        buf = self.buf
        for t, k, s, n in zip(self.log_ns.tolist(), self.key.tolist(), self.start.tolist(),
                              self.length.tolist(), strict=True):
            yield t, k, buf[s:s + n]


def as_batch(block: Any) -> RawBatch:
    """Return a reader's block of raw messages as a batch (a list of tuples is joined)."""
    return block if isinstance(block, RawBatch) else RawBatch.from_messages(block)
