"""Loading fuzzy rules files, and the optional on-disk cache of compiled gain tables.

The parsing and evaluation live in :mod:`aigtool.grid.fuzzy`, which does no I/O; this module
reads the files. The disk cache (:mod:`aigtool.diskcache`) is an optimisation only: a table's
file is keyed by the SHA-256 of the rules text and the sensor qualities, and any problem with it
(missing, unwritable, corrupt) silently falls back to compiling.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from aigtool import __version__
from aigtool.diskcache import cache_dir, read_cached, write_cached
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
        data = read_cached(path)
        try:
            table = GainTable.from_bytes(data) if data is not None else None
        except ValueError:
            table = None
        if (table is not None and table.rules_sha256 == rules.sha256
                and table.qualities == tuple(float(q) for q in qualities)):
            fuzzy.remember_table(table)
            return table
    table = fuzzy.compile_gain_table(rules, qualities)
    if use_disk_cache:
        write_cached(path, table.to_bytes())  # a read-only home must not stop a build
    return table
