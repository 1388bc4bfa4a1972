"""Recognise a log from its content and open it: :func:`open_log`.

The format comes from the first bytes of the file (magic numbers), not from its suffix: a table
of signatures, tried in order, names the format and the reader class of each, or the one-line
reason a file that is not a log is refused (point clouds, map files, archives). A folder is a
rosbag2 bag (with metadata.yaml, or a folder of storage files left without one).

======================  ==================================  ==============================
first bytes             what                                reader
======================  ==================================  ==============================
``\\x89MCAP0\\r\\n``       MCAP file                           mcapfile.McapLog
``#ROSBAG V2.0``        ROS 1 bag                           rosbag1.Rosbag1Log
``#ROSRECORD V1.2``     ROS 1 bag of format 1.2             refused, with how to convert it
``SQLite format 3\\0``   rosbag2 sqlite3 storage file        rosbag2.Rosbag2Log
``28 b5 2f fd``         zstd-compressed rosbag2 storage     rosbag2.Rosbag2Log
sync + valid header     LAURON serial capture               serialcap.SerialCapture
======================  ==================================  ==============================
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.log import LogReader

#: Bytes read from the start of a file to recognise it.
HEAD_BYTES = 4096

#: format -> (module, class) of its reader; imported on first use, so that opening an MCAP
#: file does not import the serial codec and the other way round.
READERS: dict[str, tuple[str, str]] = {
    "mcap": ("aigtool.ingest.mcapfile", "McapLog"),
    "ros2": ("aigtool.ingest.rosbag2", "Rosbag2Log"),
    "ros1": ("aigtool.ingest.rosbag1", "Rosbag1Log"),
    "serial": ("aigtool.ingest.serialcap", "SerialCapture"),
}


def _starts(*magics: bytes) -> Callable[[bytes], bool]:
    return lambda head: any(head.startswith(m) for m in magics)


def _is_pcd(head: bytes) -> bool:
    text = head[:512].lstrip()
    return text.startswith(b"# .PCD") or text.startswith(b"VERSION") and b"FIELDS" in text


def _is_serial(head: bytes) -> bool:
    from aigtool.ingest.serial import looks_like_serial

    return looks_like_serial(head)


_SURVEY_HINT = "(use it as a survey with `aigtool metrics --survey`)"


@dataclass(frozen=True)
class Signature:
    """How to recognise one kind of file from its first bytes, and what to do with it.

    Attributes
    ----------
    what : str
        Name of the kind of file, for messages.
    test : callable
        Takes the first :data:`HEAD_BYTES` bytes, returns whether they match.
    fmt : str
        Key of :data:`READERS`, or empty for a file that is refused.
    refusal : str
        The reason given when `fmt` is empty.
    """

    what: str
    test: Callable[[bytes], bool]
    fmt: str = ""
    refusal: str = ""


SIGNATURES: tuple[Signature, ...] = (
    Signature("MCAP file", _starts(b"\x89MCAP0\r\n"), "mcap"),
    Signature("ROS 1 bag", _starts(b"#ROSBAG V2.0\n"), "ros1"),
    Signature("ROS 1 bag of format 1.2", _starts(b"#ROSRECORD V1.2"), "",
              "ROS bag format 1.2 (#ROSRECORD V1.2) is not supported; convert it to format 2.0 "
              "first (in ROS 1: `rosbag filter OLD.bag NEW.bag True`)"),
    Signature("ROS 1 bag of another version", _starts(b"#ROSBAG V", b"#ROSRECORD"), "",
              "ROS bag of an unsupported version (only #ROSBAG V2.0 is read)"),
    Signature("rosbag2 sqlite3 storage", _starts(b"SQLite format 3\x00"), "ros2"),
    Signature("zstd-compressed rosbag2 storage", _starts(b"\x28\xb5\x2f\xfd"), "ros2"),
    Signature("LAS point cloud", _starts(b"LASF"), "",
              f"not a log: LAS/LAZ point cloud {_SURVEY_HINT}"),
    Signature("PCD point cloud", _is_pcd, "", f"not a log: PCD point cloud {_SURVEY_HINT}"),
    Signature("PLY file", _starts(b"ply\n", b"ply\r\n"), "",
              f"not a log: PLY point cloud or mesh {_SURVEY_HINT}"),
    Signature("aigtool map", _starts(b"\x89AIG\r\n\x1a\n"), "",
              "not a log: an aigtool map file (.aig); `aigtool diff` compares maps"),
    Signature("archive", _starts(b"PK\x03\x04", b"\x1f\x8b", b"BZh", b"\xfd7zXZ\x00",
                                 b"7z\xbc\xaf\x27\x1c"), "",
              "not a log: a compressed archive (zip, gzip, bz2, xz or 7z); extract it first"),
    Signature("serial capture", _is_serial, "serial"),
)


def reader_class(fmt: str) -> type[LogReader]:
    """Return the reader class of a format name (a key of :data:`READERS`)."""
    module, name = READERS[fmt]
    cls: type[LogReader] = getattr(importlib.import_module(module), name)
    return cls


def _read_head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(HEAD_BYTES)
    except PermissionError:
        raise IngestError(f"{path}: cannot read: permission denied") from None
    except OSError as exc:
        raise IngestError(f"{path}: cannot read: {exc.strerror or exc}") from None


def detect_format(path: str | os.PathLike[str]) -> str:
    """Return the format of the log at `path`: ``mcap``, ``ros2``, ``ros1`` or ``serial``.

    Raises
    ------
    IngestError
        The path does not exist or cannot be read, or is not a log (with the reason: a point
        cloud, an unsupported bag version, unknown bytes, ...).
    """
    p = Path(path)
    if p.is_dir():
        if not os.access(p, os.R_OK | os.X_OK):
            raise IngestError(f"{p}: cannot read folder: permission denied")
        return "ros2"
    if not p.exists():
        raise IngestError(f"{p}: no such file or folder")
    if not p.is_file():
        raise IngestError(f"{p}: not a regular file or folder")
    head = _read_head(p)
    if not head:
        raise IngestError(f"{p}: empty file, not a log")
    for sig in SIGNATURES:
        if sig.test(head):
            if not sig.fmt:
                raise IngestError(f"{p}: {sig.refusal}")
            return sig.fmt
    raise IngestError(f"{p}: not a recognised log (first bytes {head[:8].hex(' ')}); expected "
                      "an MCAP file, a ROS 1 bag, a ROS 2 bag folder or .db3, or a LAURON "
                      "serial capture")


def open_log(path: str | os.PathLike[str], *, cfg: Config | None = None) -> LogReader:
    """Return the open log at `path`, recognised from its content.

    Parameters
    ----------
    path : str or path-like
        An MCAP file, a rosbag2 folder (or bare ``.db3`` / ``.db3.zstd``), a ROS 1 bag, or a
        serial capture.
    cfg : Config, optional
        Decides topic names (``cfg.topics``); the defaults when omitted.

    Raises
    ------
    IngestError
        One line naming the file and the place: missing, unreadable, not a log, or broken.
    """
    p = Path(path)
    reader = reader_class(detect_format(p))
    return reader(p, cfg if cfg is not None else Config())
