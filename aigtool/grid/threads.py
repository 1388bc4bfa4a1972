"""The thread count of the grid's update and the shared pool of its helper threads.

The compute phase of a large batch may run in parts on several threads
(:class:`aigtool.grid.integrate.Integrator`; docs/grid.md, "Threads"); the bytes are the same
whatever the count.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

from aigtool.errors import ConfigError

__all__ = ["THREADS_ENV", "grid_threads", "pool"]

THREADS_ENV = "AIGTOOL_GRID_THREADS"
"""Environment variable with the grid's thread count (1 = single-threaded, docs/grid.md)."""


def grid_threads(value: str | None = None) -> int:
    """Return the thread count of the grid's update from `value` or :data:`THREADS_ENV`.

    Unset or empty: 1. Two threads need a free core to pay: on a loaded machine the hand-off
    waits for the scheduler and the wall-clock time grew (docs/performance.md, "Grid insertion
    vs OctoMap"). The output is the same bytes whatever the count (docs/grid.md, "Measurement
    batches").

    Raises
    ------
    ConfigError
        When the value is not an integer from 1 to 64 (one line naming the variable).
    """
    text = os.environ.get(THREADS_ENV, "") if value is None else value
    if not text.strip():
        return 1
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 64:
        raise ConfigError(f"{THREADS_ENV} must be an integer from 1 to 64, got {text!r}")
    return n


_POOL: ThreadPoolExecutor | None = None
_POOL_KEY = (0, 0)  # (workers, process id) of _POOL
_POOL_LOCK = threading.Lock()


def pool(workers: int) -> ThreadPoolExecutor:
    """Return the shared pool of `workers` helper threads (made, or remade larger, on demand).

    A forked child makes its own: the parent's threads do not exist in it.
    """
    global _POOL, _POOL_KEY
    with _POOL_LOCK:
        if _POOL is None or _POOL_KEY[0] < workers or _POOL_KEY[1] != os.getpid():
            _POOL = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="aigtool-grid")
            _POOL_KEY = (workers, os.getpid())
        return _POOL
