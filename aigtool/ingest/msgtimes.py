"""The log time of every message per topic, gathered while a log's records are decoded.

`aigtool info` reports each topic's count, rate and gaps from these times, and what its records
give from the records: one pass over the log gives both (docs/formats.md, "aigtool info").
"""

from __future__ import annotations

from array import array
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["MessageTimes"]


class MessageTimes:
    """The log time of every message, per topic, in log order: what ``message_times`` gives.

    Filled during a record pass (:meth:`LogReader.record_blocks`), a block at a time, so that
    ``aigtool info`` reads a log once for its rates and gaps and for what its records give.
    """

    def __init__(self) -> None:
        self._parts: dict[str, list[Any]] = {}

    def add(self, topic: str, t_ns: int) -> None:
        """Add one message of `topic` at log time `t_ns`."""
        parts = self._parts.get(topic)
        if parts is None:
            parts = self._parts[topic] = []
        if not parts or type(parts[-1]) is not array:
            parts.append(array("q"))
        parts[-1].append(t_ns)

    def extend(self, topic: str, t_ns: NDArray[np.int64]) -> None:
        """Add messages of `topic` at log times `t_ns` (int64, in log order)."""
        parts = self._parts.get(topic)
        if parts is None:
            parts = self._parts[topic] = []
        parts.append(t_ns)

    def arrays(self) -> dict[str, NDArray[np.int64]]:
        """Return the log times per topic, int64 arrays, topics in order of first message."""
        out = {}
        for topic, parts in self._parts.items():
            arrays = [np.frombuffer(p, dtype=np.int64) if type(p) is array else p
                      for p in parts]
            out[topic] = arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
        return out
