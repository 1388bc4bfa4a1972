"""Loading fuzzy rules files, and the optional on-disk cache of compiled gain tables.

The parsing and evaluation live in :mod:`aigtool.grid.fuzzy`, which does no I/O; this module
reads the files. The disk cache is an optimisation only: it lives under
``$XDG_CACHE_HOME/aigtool`` (``~/.cache/aigtool`` if unset), is keyed by the SHA-256 of the
rules text and the sensor qualities, and any problem with it (missing, unwritable, corrupt)
silently falls back to compiling.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from pathlib import Path

from aigtool import __version__
from aigtool.errors import ConfigError
from aigtool.grid import fuzzy
from aigtool.grid.fuzzy import GainTable, RuleSet

#: The rules shipped with aigtool.
DEFAULT_RULES_PATH = Path(__file__).resolve().parent / "grid" / "rules" / "default.rules"


def load_rules(path: str | Path | None) -> RuleSet:
    """Return the rule set parsed from the rules file at `path`.

    Parameters
    ----------
    path : str, Path or None
        A rules file; None or "" means the shipped ``aigtool/grid/rules/default.rules``.

    Raises
    ------
    ConfigError
        ``"<file>:<line>: <what>"`` if the file is missing, unreadable, not UTF-8 or malformed.
    """
    p = DEFAULT_RULES_PATH if path is None or str(path) == "" else Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{p}:0: no such rules file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}:0: is a directory, expected a rules file") from None
    except OSError as exc:
        raise ConfigError(f"{p}:0: cannot read rules file: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise ConfigError(f"{p}:{line}: not UTF-8 text (byte {exc.start})") from None
    return fuzzy.parse_rules(text, str(p))


def cache_dir() -> Path:
    """Return the directory of the on-disk gain-table cache (it may not exist)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aigtool"


def _cache_path(rules: RuleSet, qualities: Sequence[float]) -> Path:
    # everything the compiled bytes depend on: rules, qualities, compiler version and settings
    key = " ".join([rules.sha256, *(repr(float(q)) for q in qualities), __version__,
                    str(fuzzy.TABLE_FORMAT), repr(fuzzy.TABLE_TOLERANCE),
                    repr(fuzzy.TABLE_TOLERANCE_UNIFORM), str(fuzzy.TENSOR_KNOTS)])
    digest = hashlib.sha256(key.encode()).hexdigest()
    return cache_dir() / f"gains-{digest[:32]}.bin"


def gain_table(rules: RuleSet, qualities: Sequence[float], *, use_disk_cache: bool = True
               ) -> GainTable:
    """Return the compiled gain table of `rules` for `qualities`, using the caches.

    Looks in memory first, then (if `use_disk_cache`) in :func:`cache_dir`; otherwise compiles
    with :func:`aigtool.grid.fuzzy.compile_gain_table` and stores the result in both. A cache
    file that is corrupt or belongs to other rules is ignored and rewritten.
    """
    hit = fuzzy.cached_table(rules, qualities)
    if hit is not None:
        return hit
    path = _cache_path(rules, qualities)
    if use_disk_cache:
        try:
            table = GainTable.from_bytes(path.read_bytes())
        except (OSError, ValueError):
            table = None
        if (table is not None and table.rules_sha256 == rules.sha256
                and table.qualities == tuple(float(q) for q in qualities)):
            fuzzy.remember_table(table)
            return table
    table = fuzzy.compile_gain_table(rules, qualities)
    if use_disk_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".tmp{os.getpid()}")
            tmp.write_bytes(table.to_bytes())
            os.replace(tmp, path)
        except OSError:
            pass  # the cache is an optimisation; a read-only home must not stop a build
    return table
