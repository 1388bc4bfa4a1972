"""The on-disk cache of aigtool: one directory, atomic writes, every failure silent.

Two things are kept there: the compiled gain tables of the fuzzy rules (:mod:`aigtool.rules`)
and the standard ROS message definitions (:mod:`aigtool.ingest.ros.typestore`). Both are an
optimisation only: a file that is missing, unreadable, corrupt or unwritable means computing
the value again, never an error. The directory is ``$XDG_CACHE_HOME/aigtool``
(``~/.cache/aigtool`` if unset); a file name carries everything its content depends on.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """Return the directory of the on-disk cache (it may not exist)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aigtool"


def cache_path(name: str) -> Path:
    """Return the path of cache file `name` in :func:`cache_dir`."""
    return cache_dir() / name


def read_cached(path: Path) -> bytes | None:
    """Return the bytes of cache file `path`, or None when it cannot be read."""
    try:
        return path.read_bytes()
    except OSError:
        return None


def write_cached(path: Path, data: bytes) -> bool:
    """Write cache file `path` atomically (a temporary file, then a rename); return success.

    A cache that cannot be written (a read-only home, a full disk) must not stop a command:
    the failure is swallowed and False returned.
    """
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        return False
    return True
