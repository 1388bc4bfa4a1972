"""The messages of a log as they are stored, for copying them into an MCAP file.

``aigtool export --with-log`` merges the original log into the exported file, so that the laser,
the joints and the map play together. Each message keeps its bytes, topic, log time and message
definition:

- MCAP: schema, channel and message records as they are (``mcap`` reader, log-time order);
- rosbag2 (sqlite3 or mcap storage): CDR messages with their ``ros2msg`` / ``ros2idl``
  definitions (``rosbags``); a connection without a definition gets the standard one of its
  type when there is one;
- ROS 1 bag: the ROS 1 serialisation, message encoding ``ros1``, schema ``ros1msg`` named
  ``pkg/Type`` (the MCAP ros1 profile);
- serial capture: it holds no ROS messages; its records are written as the ROS 2 messages
  aigtool's log writers use (:func:`aigtool.ingest.ros.encode.encode_records`), so the same
  values appear under the configured topics.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from aigtool.config import Config
from aigtool.errors import IngestError

__all__ = ["LogMessage", "log_messages"]


@dataclass(frozen=True)
class LogMessage:
    """One stored message of a log, with what an MCAP channel and schema need."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    log_time: int
    publish_time: int
    data: bytes
    metadata: dict[str, str] = field(default_factory=dict)


def _mcap_messages(path: Path) -> Iterator[LogMessage]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with path.open("rb") as f:
        try:
            for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
                yield LogMessage(channel.topic, schema.name if schema else "",
                                 schema.encoding if schema else "",
                                 bytes(schema.data) if schema else b"",
                                 channel.message_encoding, msg.log_time, msg.publish_time,
                                 bytes(msg.data), dict(channel.metadata))
        except (McapError, ValueError, EOFError) as exc:
            raise IngestError(f"{path}: cannot read its messages to copy them: {exc}") from None


def _standard_definition(msgtype: str, ros_version: int) -> str:
    from aigtool.ingest.ros.typestore import builtin_store

    store = builtin_store(ros_version)
    if msgtype not in store.fielddefs:
        return ""
    text, _ = store.generate_msgdef(msgtype, ros_version=ros_version)
    return str(text)


def _rosbags_messages(path: Path, ros_version: int) -> Iterator[LogMessage]:
    from rosbags.interfaces import MessageDefinitionFormat

    if ros_version == 1:
        from rosbags.rosbag1 import Reader as Reader1

        reader: Reader1 | object = Reader1(path)
    else:
        from rosbags.rosbag2 import Reader as Reader2

        reader = Reader2(path)
    try:
        with reader as r:  # type: ignore[attr-defined]
            schemas = {}
            for conn in r.connections:
                text = conn.msgdef.data or _standard_definition(conn.msgtype, ros_version)
                if ros_version == 1:
                    schemas[conn.id] = (conn.msgtype.replace("/msg/", "/"), "ros1msg", "ros1",
                                        text)
                else:
                    idl = conn.msgdef.format == MessageDefinitionFormat.IDL
                    schemas[conn.id] = (conn.msgtype, "ros2idl" if idl else "ros2msg",
                                        conn.ext.serialization_format or "cdr", text)
            for conn, t_ns, raw in r.messages():
                name, enc, msg_enc, text = schemas[conn.id]
                yield LogMessage(conn.topic, name, enc, text.encode(), msg_enc, int(t_ns),
                                 int(t_ns), bytes(raw))
    except IngestError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises its own classes per storage
        raise IngestError(f"{path}: cannot read its messages to copy them: "
                          f"{type(exc).__name__}: {exc}") from None


def _serial_messages(path: Path, cfg: Config) -> Iterator[LogMessage]:
    from aigtool.ingest.detect import open_log
    from aigtool.ingest.ros.encode import encode_records, ros2_definition

    with open_log(path, cfg=cfg) as reader:
        records = [rec for block in reader.record_blocks() for rec in block]
    records.sort(key=lambda r: r.t_ns)
    for out in encode_records(records, cfg, cdr=True):
        text, _ = ros2_definition(out.msgtype)
        yield LogMessage(out.topic, out.msgtype, "ros2msg", text.encode(), "cdr", out.t_ns,
                         out.t_ns, out.data)


def log_messages(path: str | os.PathLike[str], cfg: Config) -> Iterator[LogMessage]:
    """Yield the messages of the log at `path` in log-time order (see the module docstring).

    Raises
    ------
    IngestError
        The log is missing or cannot be read.
    """
    from aigtool.ingest.detect import detect_format

    p = Path(path)
    fmt = detect_format(p)
    if fmt == "mcap":
        return _mcap_messages(p)
    if fmt in ("ros1", "ros2"):
        return _rosbags_messages(p, 1 if fmt == "ros1" else 2)
    return _serial_messages(p, cfg)
