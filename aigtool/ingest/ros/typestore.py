"""How the message types of a log decode: rosbags typestores, and :class:`TypeResolver`.

A definition the log carries that equals a standard one (after :func:`normalize_definition`)
decodes with rosbags' built-in store, and with the hand-written decoders; any other is parsed
into a typestore of its own; types without a definition fall back to :func:`builtin_store`.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, partial
from pathlib import Path
from typing import Any

from aigtool import __version__
from aigtool.diskcache import cache_path, read_cached, write_cached
from aigtool.ingest.ros.names import LAYOUT_ALIASES, TF_MESSAGE, normalize_msgtype

# tf2_msgs is not in rosbags' ROS 1 store; its definition is the same text in ROS 1 and 2.
_TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"


@cache
def builtin_store(ros_version: int) -> Any:
    """Return rosbags' built-in typestore: ROS 1 Noetic, or ROS 2 Humble (the common LTS).

    The ROS 1 store is extended with tf2_msgs/TFMessage, which rosbags ships only for ROS 2.
    Callers must not register types in it (it is shared); see :class:`TypeResolver`.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if ros_version == 1:
        store = get_typestore(Stores.ROS1_NOETIC)
        store.register(get_types_from_msg(_TF_MESSAGE_MSG, TF_MESSAGE))
        return store
    return get_typestore(Stores.ROS2_HUMBLE)


@cache
def _latest_store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST)


def _standard_stores(ros_version: int) -> list[Any]:
    # The layouts the fast decoders assume: Humble's and the latest distribution's for ROS 2
    # (sensor_msgs/Range gained a trailing `variance` in Jazzy, which the decoder ignores).
    return [builtin_store(1)] if ros_version == 1 else [builtin_store(2), _latest_store()]


def _same_fields(a: Any, b: Any) -> bool:
    return [(x[0].lower(), x[1]) for x in a[1]] == [(x[0].lower(), x[1]) for x in b[1]]


_SEPARATOR = re.compile(r"^={3,}\s*$", re.MULTILINE)


def normalize_definition(text: str, msgtype: str) -> tuple[tuple[str, tuple[str, ...]], ...] | None:
    """Return a definition text reduced to what decides the layout, or None for IDL.

    Comments, blank lines, spacing and field default values are dropped; the dependency
    sections (``MSG: pkg/Type`` after a line of ``=``) are sorted by name. Two texts with the
    same result describe the same messages, which lets the common case (the log carries the
    standard definition, with or without comments) skip parsing the text.
    """
    out: dict[str, tuple[str, ...]] = {}
    for i, section in enumerate(_SEPARATOR.split(text)):
        lines = []
        name = msgtype if i == 0 else ""
        for raw in section.splitlines():
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            if not name:
                if line.startswith("IDL:"):
                    return None
                if line.startswith("MSG:"):
                    name = normalize_msgtype(line[4:].strip())
                    continue
            if "=" in line:
                typ, _, rest = line.partition(" ")
                cname, _, value = rest.partition("=")
                lines.append(f"{typ} {cname.strip()}={value.strip()}")
            else:
                tokens = line.split()
                lines.append(" ".join(tokens[:2]))
        if name:
            out[name] = tuple(lines)
    return tuple(sorted(out.items()))


# The standard definitions (normalised) and ROS 1 md5sums come from rosbags' typestores, whose
# import costs ~0.2 s; they are kept in the disk cache (aigtool.diskcache) per rosbags version.
_DEFINITIONS_FORMAT = 1


def rosbags_version() -> str | None:
    """Return the installed rosbags' version (None: not found).

    From the name of its ``rosbags-<version>.dist-info`` folder beside the package when there
    is exactly one (a directory listing), else from :func:`importlib.metadata.version`, whose
    import and scan of every installed distribution cost 20-90 ms of ``aigtool info``.
    """
    import importlib.util

    try:
        spec = importlib.util.find_spec("rosbags")
    except (ImportError, ValueError):
        spec = None
    for where in (spec.submodule_search_locations or []) if spec is not None else []:
        try:
            names = os.listdir(Path(where).parent)
        except OSError:
            continue
        found = [m.group(1) for m in map(_DIST_INFO.fullmatch, names) if m]
        if len(found) == 1:
            return found[0]
        break
    try:
        from importlib.metadata import version

        return version("rosbags")
    except Exception:  # noqa: BLE001 - no version to key the file by
        return None


_DIST_INFO = re.compile(r"rosbags-([^-]+)\.dist-info")


def _definitions_path() -> Path | None:
    rosbags = rosbags_version()
    if rosbags is None:  # no version to key the file by: no file
        return None
    return cache_path(f"ros-definitions-{__version__}-{_DEFINITIONS_FORMAT}-rosbags-{rosbags}.json")


@cache
def _definitions() -> dict[str, Any]:
    path = _definitions_path()
    raw = read_cached(path) if path is not None else None
    try:
        data = json.loads(raw.decode("utf-8")) if raw is not None else {}
    except ValueError:
        data = {}
    return data if isinstance(data, dict) else {}


def _remember_definition(key: str, value: Any) -> None:
    known = _definitions()
    known[key] = value
    path = _definitions_path()
    if path is not None:
        write_cached(path, json.dumps(known, sort_keys=True).encode("utf-8"))


def _standard_store(ros_version: int, index: int) -> Any:
    return _standard_stores(ros_version)[index]


@cache
def _standard_texts(ros_version: int, msgtype: str) -> tuple[tuple[Any, Any], ...]:
    """Return (normalised standard definition, its store's factory) of each standard store."""
    key = f"texts {ros_version} {msgtype}"
    entry: Any = _definitions().get(key)
    try:
        found = [(int(i), tuple((str(name), tuple(str(x) for x in lines))
                                for name, lines in norm)) for i, norm in entry]
    except (TypeError, ValueError):  # not in the file (None), or not what it should hold
        found = []
        for i, store in enumerate(_standard_stores(ros_version)):
            if msgtype in store.fielddefs:
                text, _ = store.generate_msgdef(msgtype, ros_version=ros_version)
                norm = normalize_definition(text, msgtype)
                if norm is not None:
                    found.append((i, norm))
        _remember_definition(key, found)
    return tuple((norm, partial(_standard_store, ros_version, i)) for i, norm in found)


@cache
def _standard_md5(msgtype: str) -> str:
    """Return the md5sum of a standard ROS 1 type (rosbags' Noetic store), "" for others."""
    key = f"md5 {msgtype}"
    md5 = _definitions().get(key)
    if isinstance(md5, str):
        return md5
    try:
        store = builtin_store(1)
        md5 = str(store.generate_msgdef(msgtype)[1]) if msgtype in store.fielddefs else ""
    except Exception:  # noqa: BLE001 - not a standard type: no shortcut
        md5 = ""
    _remember_definition(key, md5)
    return md5


@dataclass
class Resolved:
    """How one (type, definition) pair decodes: whether it is standard, and its typestore.

    The typestore is built on first use (:attr:`store`): generating rosbags' deserialisers
    takes tens of milliseconds per type, and the fast decoders of standard types need none.
    """

    standard: bool
    source: str  # "log", "built-in" or "none"
    problem: str = ""
    factory: Callable[[], Any] | None = None
    _store: Any = None

    @property
    def decodable(self) -> bool:
        """Return whether messages of this type can be decoded at all."""
        return self.factory is not None

    @property
    def store(self) -> Any:
        """Return the typestore that deserialises the type (None if not decodable)."""
        if self._store is None and self.factory is not None:
            self._store = self.factory()
        return self._store


def _store_from_types(types: Any, ros_version: int) -> Any:
    from rosbags.typesys.store import Typestore

    store = Typestore()
    if ros_version == 1:
        # ROS 1 `time` and `duration` are built-ins: no definition text has them.
        builtin = builtin_store(1)
        store.register({k: builtin.fielddefs[k] for k in (
            "builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")})
    store.register(types)
    return store


# (ros version, type, definition, format, digest) -> Resolved; shared by all readers, so that
# opening many logs of the same types parses each definition once per process.
_RESOLVED: dict[tuple[int, str, str, str, str], Resolved] = {}


class TypeResolver:
    """How the types of one log decode, from the definitions it carries.

    A definition equal to a standard one (after :func:`normalize_definition`) decodes with
    rosbags' built-in store; any other is parsed into a typestore of its own (definitions of
    one type may differ between logs and even between connections of one ROS 1 bag, and
    rosbags refuses to register a conflicting definition in a shared store); types without a
    definition fall back to :func:`builtin_store`.
    """

    def __init__(self, ros_version: int) -> None:
        self.ros_version = ros_version

    def resolve(self, msgtype: str, definition: str, fmt: str, digest: str = "") -> Resolved:
        """Return how messages of `msgtype` with this definition text are decoded.

        Parameters
        ----------
        msgtype : str
            Normalised type name.
        definition : str
            The message definition as the log stores it (empty if none).
        fmt : str
            ``ros2msg``, ``ros2idl``, ``ros1msg`` or empty.
        digest : str
            ROS 1 md5sum (compared with the standard one), or empty.
        """
        key = (self.ros_version, msgtype, definition, fmt, digest)
        hit = _RESOLVED.get(key)
        if hit is None:
            hit = _RESOLVED[key] = self._resolve(msgtype, definition, fmt, digest)
        return hit

    def _resolve(self, msgtype: str, definition: str, fmt: str, digest: str) -> Resolved:
        v = self.ros_version
        if v == 1 and digest and _standard_md5(msgtype) == digest:
            return Resolved(True, "log", factory=partial(builtin_store, 1))
        if definition.strip() and fmt != "ros2idl":
            norm = normalize_definition(definition, msgtype)
            for std_norm, factory in _standard_texts(v, msgtype):
                if norm == std_norm:
                    return Resolved(True, "log", factory=factory)
        builtin = builtin_store(v)
        if definition.strip():
            # rosbags' parsers only for a definition that is not a standard one (~0.03 s import)
            from rosbags.typesys import get_types_from_idl, get_types_from_msg

            try:
                if fmt == "ros2idl" or definition.lstrip().startswith("=" * 80 + "\nIDL:"):
                    types = get_types_from_idl(definition)
                else:
                    types = get_types_from_msg(definition, msgtype)
                if msgtype not in types:
                    raise ValueError(f"the definition does not define {msgtype}")
            except Exception as exc:  # noqa: BLE001 - any parse failure means: not decodable
                problem = f"message definition in the log cannot be parsed: {one_line(exc)}"
                if msgtype in builtin.fielddefs:
                    return Resolved(True, "built-in", problem, factory=lambda: builtin)
                return Resolved(False, "none", problem)
            standard = all(
                any(LAYOUT_ALIASES.get(name, name) in store.fielddefs
                    and _same_fields(types[name],
                                     store.fielddefs[LAYOUT_ALIASES.get(name, name)])
                    for store in _standard_stores(v))
                for name in types)
            return Resolved(standard, "log", factory=lambda: _store_from_types(types, v))
        if msgtype in builtin.fielddefs:
            return Resolved(True, "built-in", factory=lambda: builtin)
        return Resolved(False, "none", "no message definition in the log and not a standard type")


def one_line(exc: BaseException) -> str:
    """Return an exception's text on one line, at most 200 characters (else its type name)."""
    text = " ".join(str(exc).split())
    return text[:200] if text else type(exc).__name__
