"""ROS 2 bags (rosbag2): a folder with metadata.yaml and sqlite3 or mcap storage files.

Handled: metadata.yaml versions 1-9; sqlite3 databases of every schema rosbag2 has written
(with or without the ``message_definitions`` table); mcap storage (read with
:mod:`aigtool.ingest.mcapfile`); bags split over several files (messages merged in log-time
order across them); zstd compression of whole files (``compression_mode: file``, decompressed in
memory) and of every message (``compression_mode: message``). A bare ``.db3`` file, a
zstd-compressed ``.db3.zstd``, and a folder of storage files whose metadata.yaml was never
written (the recording was killed) open too.

This reader reads metadata.yaml and the storage files itself rather than through
``rosbags.rosbag2.Reader``: rosbags matches the topics of metadata.yaml with those of the storage
files by their QoS profiles, and returns no messages at all, without an error, when the two
disagree (the rosbag2 talker test bags: 0 of 20 messages); it also reads split files one after
the other instead of merging them by time. The relative_file_paths of old bags include the bag
folder's name (PlotJuggler's rosbag2_test); a listed file is looked up as given, then by its name
alone. Messages are decoded by :mod:`aigtool.ingest.ros`, with typestores built from
the bag's message definitions (``message_definitions`` table, mcap schemas) where present.
"""

from __future__ import annotations

import heapq
import re
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import zstd_decompress, zstd_decompress_frame
from aigtool.ingest.mcap_records import MCAP_MAGIC
from aigtool.ingest.mcapfile import McapContainer
from aigtool.ingest.rawbatch import RawBatch, as_batch
from aigtool.ingest.ros.names import normalize_msgtype
from aigtool.ingest.ros.reader import RosConnection, RosLogReader

SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
STORAGE_SUFFIXES = (".db3", ".mcap", ".db3.zstd", ".mcap.zstd")

RawMessage = tuple[int, int, bytes]


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# ---------------------------------------------------------------- metadata.yaml

@dataclass
class BagMetadata:
    """The parts of metadata.yaml the reader uses."""

    version: int
    storage: str
    files: list[str]
    compression_mode: str  # "", "file" or "message"
    compression_format: str
    message_count: int
    topics: list[tuple[str, str, str]]  # (name, normalised type, serialization format)
    distro: str = ""
    start_ns: int | None = None
    duration_ns: int | None = None


def read_metadata(path: Path) -> BagMetadata:
    """Return the metadata of a rosbag2 folder's metadata.yaml (versions 1-9).

    Raises
    ------
    IngestError
        The file is unreadable, not YAML, or lacks a key every version has.
    """
    from ruamel.yaml import YAML

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise IngestError(f"{path}: cannot read: {_one_line(exc)}") from None
    try:
        doc = YAML(typ="safe", pure=True).load(text)
    except Exception as exc:  # noqa: BLE001 - ruamel raises many YAMLError subclasses
        raise IngestError(f"{path}: not valid YAML: {_one_line(exc)[:200]}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise IngestError(f"{path}: expected a 'rosbag2_bagfile_information' mapping")

    def need(key: str, typ: type | tuple[type, ...]) -> Any:
        value = info.get(key)
        if not isinstance(value, typ) or isinstance(value, bool) and typ is int:
            raise IngestError(f"{path}: key 'rosbag2_bagfile_information.{key}' missing or of "
                              f"the wrong type (found {value!r:.60})")
        return value

    version = need("version", int)
    if version < 1 or version > 9:
        raise IngestError(f"{path}: rosbag2 metadata version {version} is not supported "
                          "(expected 1-9)")
    storage = need("storage_identifier", str)
    files = need("relative_file_paths", list)
    if not all(isinstance(f, str) for f in files):
        raise IngestError(f"{path}: 'relative_file_paths' must list file names")
    mode = str(info.get("compression_mode") or "").strip().lower()
    mode = "" if mode == "none" else mode
    fmt = str(info.get("compression_format") or "").strip().lower()
    if mode not in ("", "file", "message"):
        raise IngestError(f"{path}: compression_mode {mode!r} is not supported (expected none, "
                          "file or message)")
    if mode and fmt != "zstd":
        raise IngestError(f"{path}: compression_format {fmt!r} is not supported (expected zstd)")
    topics = []
    entries = info.get("topics_with_message_count") or []
    if not isinstance(entries, list):
        raise IngestError(f"{path}: 'topics_with_message_count' must be a list")
    for i, entry in enumerate(entries):
        meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
        if not isinstance(meta, dict) or not isinstance(meta.get("name"), str):
            raise IngestError(f"{path}: topics_with_message_count[{i}] has no topic_metadata "
                              "name")
        topics.append((meta["name"], normalize_msgtype(str(meta.get("type", ""))),
                       str(meta.get("serialization_format", "cdr"))))
    count = info.get("message_count")

    def ns(key: str, sub: str) -> int | None:
        v = info.get(key)
        v = v.get(sub) if isinstance(v, dict) else None
        return v if isinstance(v, int) and not isinstance(v, bool) else None

    return BagMetadata(version, storage, files, mode, fmt,
                       count if isinstance(count, int) else -1, topics,
                       str(info.get("ros_distro") or ""),
                       ns("starting_time", "nanoseconds_since_epoch"),
                       ns("duration", "nanoseconds"))


# ---------------------------------------------------------------- storage readers

class SqliteStorage:
    """One rosbag2 sqlite3 database: topics, definitions, counts and messages.

    Parameters
    ----------
    source : Path or bytes
        The database file, or its content (a decompressed ``.db3.zstd``).
    label : str
        How errors name the file.
    """

    def __init__(self, source: Path | bytes, label: str) -> None:
        self.label = label
        try:
            if isinstance(source, bytes):
                if len(source) > 19 and source[18:20] == b"\x02\x02":
                    # A database in WAL mode (rosbag2 records in it) cannot be opened from
                    # memory; header bytes 18-19 = 1 make the copy a rollback-journal one.
                    source = source[:18] + b"\x01\x01" + source[20:]
                self.con = sqlite3.connect(":memory:")
                self.con.deserialize(source)
            else:
                uri = source.resolve().as_uri() + "?mode=ro&immutable=1"
                self.con = sqlite3.connect(uri, uri=True)
            # Damaged text must not stop the reader (a topic name is shown, not parsed).
            self.con.text_factory = lambda b: b.decode("utf-8", "replace")
            self._load()
        except (sqlite3.Error, UnicodeDecodeError, OverflowError, MemoryError) as exc:
            raise IngestError(f"{label}: not a readable rosbag2 sqlite3 database: "
                              f"{_one_line(exc)}") from None

    def _load(self) -> None:
        cur = self.con.cursor()
        tables = {r[0] for r in cur.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"messages", "topics"} <= tables:
            raise IngestError(f"{self.label}: sqlite3 database without the rosbag2 'messages' "
                              f"and 'topics' tables (has: {', '.join(sorted(tables)) or 'none'})")
        defs: dict[str, tuple[str, str]] = {}
        if "message_definitions" in tables:
            for name, enc, text in cur.execute(
                    "SELECT topic_type, encoding, encoded_message_definition "
                    "FROM message_definitions ORDER BY id"):
                if text:
                    defs.setdefault(str(name), (str(enc), str(text)))
        cols = {r[1] for r in cur.execute("PRAGMA table_info(topics)")}
        hash_col = ", type_description_hash" if "type_description_hash" in cols else ", ''"
        counts = {tid: (n, lo, hi) for tid, n, lo, hi in cur.execute(
            "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages "
            "GROUP BY topic_id")}
        for tid, (_n, lo, hi) in counts.items():
            if type(tid) is not int or type(lo) is not int or type(hi) is not int:
                raise IngestError(f"{self.label}: messages table holds a topic_id or timestamp "
                                  f"that is not an integer (topic_id {tid!r}: timestamps {lo!r} "
                                  f"to {hi!r}; corrupt database?)")
        self.topics: list[tuple[int, str, str, str, str, str, str, int]] = []
        for tid, name, typ, ser, digest in cur.execute(
                f"SELECT id, name, type, serialization_format{hash_col} FROM topics ORDER BY id"):
            msgtype = normalize_msgtype(str(typ))
            enc, text = defs.get(str(typ), defs.get(msgtype, ("", "")))
            self.topics.append((int(tid), str(name), msgtype, str(ser), text, enc,
                                str(digest or ""), counts.get(tid, (0, None, None))[0]))
        unknown = sorted(set(counts) - {t[0] for t in self.topics})
        if unknown:
            raise IngestError(f"{self.label}: messages table refers to topic id {unknown[0]}, "
                              "which the topics table lacks")
        times = [(lo, hi) for n, lo, hi in counts.values() if n]
        self.start_ns = min(t[0] for t in times) if times else None
        self.end_ns = max(t[1] for t in times) if times else None

    def messages(self) -> Iterator[RawMessage]:
        """Return an iterator over (timestamp ns, topic id, data) ordered by time, then row."""
        i = 0
        try:
            for t, tid, data in self.con.execute(
                    "SELECT timestamp, topic_id, data FROM messages ORDER BY timestamp, id"):
                if type(t) is not int or type(tid) is not int or type(data) is not bytes:
                    raise IngestError(f"{self.label}: message row {i}: expected integer "
                                      f"timestamp and topic_id and a blob, found "
                                      f"{type(t).__name__}, {type(tid).__name__}, "
                                      f"{type(data).__name__} (corrupt database?)")
                yield t, tid, data
                i += 1
        except (sqlite3.Error, UnicodeDecodeError, OverflowError, MemoryError) as exc:
            raise IngestError(f"{self.label}: message row {i}: SQLite error: "
                              f"{_one_line(exc)}") from None

    def close(self) -> None:
        """Close the database."""
        self.con.close()


def _load_file(path: Path, compressed: bool, label: str) -> Path | bytes:
    """Return the storage file, or its decompressed content for whole-file compression."""
    if not compressed:
        return path
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise IngestError(f"{label}: cannot read: {exc.strerror}") from None
    if not data.startswith(ZSTD_MAGIC):
        raise IngestError(f"{label}: expected a zstd-compressed file (compression_mode file), "
                          f"found first bytes {data[:4].hex(' ')}")
    try:
        return zstd_decompress(data)
    except Exception as exc:  # noqa: BLE001 - zstd errors vary by module
        raise IngestError(f"{label}: bad zstd data: {_one_line(exc)}") from None


def _kind_of(source: Path | bytes, label: str) -> str:
    if isinstance(source, bytes):
        head = source[:16]
    else:
        try:
            with open(source, "rb") as f:
                head = f.read(16)
        except OSError as exc:
            raise IngestError(f"{label}: cannot read: {exc.strerror}") from None
    if head.startswith(SQLITE_MAGIC):
        return "sqlite3"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    raise IngestError(f"{label}: not a rosbag2 storage file (first bytes {head[:8].hex(' ')}: "
                      "neither SQLite nor MCAP)")


def _natural(name: str) -> list[Any]:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


# ---------------------------------------------------------------- the reader

class Rosbag2Log(RosLogReader):
    """A rosbag2 folder (or a bare ``.db3`` / ``.db3.zstd``) as a LogReader."""

    format = "ros2"
    ros_version = 2

    def __init__(self, path: Path, cfg: Config) -> None:
        super().__init__(path, cfg)
        self._sqlite: list[tuple[SqliteStorage, dict[int, int]]] = []
        self._mcap: list[tuple[McapContainer, dict[int, int]]] = []
        self._message_zstd = False
        extra: list[tuple[str, str]] = []
        meta: BagMetadata | None = None
        if path.is_dir():
            mpath = path / "metadata.yaml"
            if mpath.is_file():
                meta = read_metadata(mpath)
                files = [self._locate(path, f) for f in meta.files]
                compressed = meta.compression_mode == "file"
                self._message_zstd = meta.compression_mode == "message"
                extra = [(t[0], t[1]) for t in meta.topics]
            else:
                files = sorted((p for p in path.iterdir()
                                if p.is_file() and p.name.endswith(STORAGE_SUFFIXES)),
                               key=lambda p: _natural(p.name))
                if not files:
                    subs = sorted(p.name for p in path.iterdir()
                                  if (p / "metadata.yaml").is_file())
                    hint = f" (did you mean {path / subs[0]}?)" if subs else ""
                    raise IngestError(f"{path}: folder without metadata.yaml and without "
                                      f"rosbag2 storage files (.db3, .mcap){hint}")
                compressed = False
                self.note(f"no metadata.yaml: read the {len(files)} storage file(s) of the "
                          "folder directly")
        else:
            files, compressed = [path], False
        keys: dict[tuple[str, str, str], RosConnection] = {}
        for f in files:
            is_zstd = compressed or f.name.endswith(".zstd")
            self._add_file(f, is_zstd, keys)
        self.connections = sorted(keys.values(), key=lambda c: c.key)
        count = sum(c.count for c in self.connections)
        starts = [s.start_ns for s, _ in self._sqlite] + [m.start_ns for m, _ in self._mcap]
        ends = [s.end_ns for s, _ in self._sqlite] + [m.end_ns for m, _ in self._mcap]
        start_ns = min((t for t in starts if t is not None), default=None)
        end_ns = max((t for t in ends if t is not None), default=None)
        if meta is not None and 0 <= meta.message_count != count:
            self.note(f"metadata.yaml counts {meta.message_count} messages, the storage files "
                      f"hold {count}")
        if (meta is not None and meta.start_ns is not None and start_ns is not None
                and (meta.start_ns, meta.duration_ns) != (start_ns, (end_ns or 0) - start_ns)):
            self.note(f"metadata.yaml gives start {meta.start_ns} ns and duration "
                      f"{meta.duration_ns} ns; the messages span {start_ns} to "
                      f"{end_ns} ns (the messages' times are used)")
        storages = sorted({"sqlite3" for _ in self._sqlite} | {"mcap" for _ in self._mcap})
        parts = [f"rosbag2 v{meta.version}" if meta else "rosbag2 storage without metadata.yaml",
                 f"{'/'.join(storages)} storage",
                 f"{len(files)} file{'s' if len(files) != 1 else ''}"]
        if meta and meta.compression_mode:
            parts.append(f"zstd {meta.compression_mode} compression")
        elif compressed or any(f.name.endswith(".zstd") for f in files):
            parts.append("zstd file compression")
        if self._mcap:
            comp = sorted({c or "uncompressed" for m, _ in self._mcap for c in m.compressions})
            if comp:
                parts.append(f"mcap chunks {', '.join(comp)}")
        self._finish_open(", ".join(parts), start_ns, end_ns, count, extra)

    def _locate(self, folder: Path, name: str) -> Path:
        direct = folder / name
        if direct.is_file():
            return direct
        by_name = folder / PurePath(name).name
        if by_name.is_file():
            return by_name
        raise IngestError(f"{folder / 'metadata.yaml'}: lists storage file {name!r}, which is "
                          f"not in {folder}")

    def _add_file(self, f: Path, compressed: bool,
                  keys: dict[tuple[str, str, str], RosConnection]) -> None:
        label = str(f)
        source = _load_file(f, compressed, label)
        kind = _kind_of(source, label)
        local: dict[int, int] = {}
        rows: list[tuple[int, str, str, str, str, str, str, int]]
        if kind == "sqlite3":
            store = SqliteStorage(source, label)
            rows = store.topics
            self._sqlite.append((store, local))
        else:
            mc = McapContainer(source, label, defects=self.defects, strict=self.strict)
            rows = [(c.key, c.topic, c.msgtype, c.encoding, c.definition, c.definition_format,
                     c.digest, c.count) for c in mc.connections()]
            self._mcap.append((mc, local))
        for tid, topic, msgtype, enc, text, fmt, digest, count in rows:
            ident = (topic, msgtype, enc)
            have = keys.get(ident)
            if have is None:
                have = RosConnection(len(keys) + 1, topic, msgtype, enc, text, fmt, digest, 0)
            elif not have.definition and text:
                have = RosConnection(have.key, topic, msgtype, enc, text, fmt, digest,
                                     have.count)
            keys[ident] = RosConnection(have.key, topic, msgtype, enc, have.definition,
                                        have.definition_format, have.digest,
                                        have.count + count)
            local[tid] = have.key

    def _file_messages(self, it: Iterator[RawMessage], local: dict[int, int],
                       label: str, first: int = 0) -> Iterator[RawMessage]:
        zstd = self._message_zstd
        for i, (t, tid, data) in enumerate(it, start=first):
            key = local.get(tid)
            if key is None:
                raise IngestError(f"{label}: message {i} refers to topic id {tid}, which the "
                                  "file does not define")
            if zstd:
                try:
                    data = zstd_decompress_frame(data)
                except Exception as exc:  # noqa: BLE001 - zstd errors vary by module
                    raise IngestError(f"{label}: message {i} (log time {t} ns): bad zstd "
                                      f"data: {_one_line(exc)}") from None
            yield t, key, data

    def _raw(self) -> Iterator[RawMessage]:
        streams = [self._file_messages(s.messages(), local, s.label) for s, local in self._sqlite]
        streams += [self._file_messages(m.messages(), local, m.label) for m, local in self._mcap]
        if len(streams) == 1:
            yield from streams[0]
        else:
            yield from heapq.merge(*streams, key=lambda m: m[0])

    def _raw_blocks(self) -> Iterator[Sequence[RawMessage]]:
        if self._sqlite or len(self._mcap) != 1 or self._message_zstd:
            yield from super()._raw_blocks()
            return
        # One MCAP file, messages not compressed one by one: its chunks, with the file's
        # topic ids mapped to the bag's connection keys.
        mc, local = self._mcap[0]
        done = 0
        table = np.full(1 << 16, -1, dtype=np.int64)  # MCAP channel ids are 16-bit
        for tid, key in local.items():
            if 0 <= tid < len(table):
                table[tid] = key
        for block in mc.message_blocks():
            raw = as_batch(block)
            keys = table[raw.key] if len(raw) else raw.key
            if bool((keys >= 0).all()):
                yield RawBatch(raw.buf, raw.start, raw.length, raw.log_ns, keys)
            else:  # a topic id the file does not define: the error of _file_messages
                yield list(self._file_messages(iter(raw), local, mc.label, done))
            done += len(raw)

    def close(self) -> None:
        """Close the sqlite3 databases."""
        for s, _ in self._sqlite:
            s.close()
