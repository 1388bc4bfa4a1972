"""Write records as a rosbag2 folder (:func:`write_ros2`); its reader is aigtool.ingest.rosbag2.

The layout: metadata.yaml version 9 with mcap storage and zstd chunk compression
(``rosbags.rosbag2.Writer``, ``CompressionMode.STORAGE``), the smallest of the rosbag2 layouts,
and one file. The messages are serialised by :func:`aigtool.ingest.ros.encode.encode_records`.
"""

from __future__ import annotations

from pathlib import Path

from aigtool.config import Config
from aigtool.ingest.records import Record
from aigtool.ingest.ros.encode import encode_records, ros2_definition

# Durations rosbag2 writes for "infinite" in QoS profiles.
_INFINITE = (9223372036, 854775807)


def tf_static_qos() -> list[object]:
    """Return the QoS profile of /tf_static: reliable, transient local (latched), depth 1."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    inf = QosTime(*_INFINITE)
    return [Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                inf, inf, QosLiveliness.AUTOMATIC, inf, False)]


def qos_yaml(qos: list[object]) -> str:
    """Return QoS profiles as the YAML text rosbag2 and MCAP store (metadata version 9)."""
    from io import StringIO

    from rosbags.rosbag2.metadata import dump_qos_v9
    from ruamel.yaml import YAML

    stream = StringIO()
    yaml = YAML(typ="safe", pure=True)
    yaml.default_flow_style = False
    yaml.dump(dump_qos_v9(qos), stream)  # type: ignore[arg-type]
    return stream.getvalue().strip()


def write_ros2(records: list[Record], path: Path, cfg: Config) -> None:
    """Write `records` (in time order) as a rosbag2 folder at `path` (mcap storage, zstd).

    Topics come from ``cfg.topics``; ``/tf_static`` is offered latched (transient local).
    """
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    conns: dict[str, object] = {}
    with writer:
        write = writer.write
        for out in encode_records(records, cfg, cdr=True):
            conn = conns.get(out.topic)
            if conn is None:
                text, rihs01 = ros2_definition(out.msgtype)
                qos = tf_static_qos() if out.topic == cfg.topics.tf_static else []
                conn = conns[out.topic] = writer.add_connection(
                    out.topic, out.msgtype, msgdef=text, rihs01=rihs01,
                    offered_qos_profiles=qos)  # type: ignore[arg-type]
            write(conn, out.t_ns, out.data)  # type: ignore[arg-type]
