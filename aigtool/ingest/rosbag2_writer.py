"""Write records as a rosbag2 folder (:func:`write_ros2`); its reader is aigtool.ingest.rosbag2.

The layout: metadata.yaml version 9 with mcap storage and zstd chunk compression
(``rosbags.rosbag2.Writer``, ``CompressionMode.STORAGE``), the smallest of the rosbag2 layouts,
and one file. The messages are serialised by :func:`aigtool.ingest.ros.encode.encode_records`.
rosbags writes each chunk's CRC as 0 ("not computed"); :func:`fill_chunk_crcs` then writes the
CRC-32 of every chunk's records in place, so a flipped byte is found on reading (docs/formats.md).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from aigtool.config import Config
from aigtool.ingest.log import decompress_chunk
from aigtool.ingest.mcap_records import OP_CHUNK, OP_FOOTER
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
    for storage in sorted(path.glob("*.mcap")):
        fill_chunk_crcs(storage)


_OPLEN = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression length


def fill_chunk_crcs(path: Path) -> int:
    """Return the number of chunks of the MCAP file at `path` whose zero CRC was filled in.

    Walks the records from the magic to the Footer and, for each Chunk whose CRC is 0, writes
    the CRC-32 of its decompressed records in place; no length or offset changes.
    """
    filled = 0
    with open(path, "r+b") as f:
        pos = 8
        while True:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                return filled
            op, length = _OPLEN.unpack(head)
            if op == OP_FOOTER:
                return filled
            if op == OP_CHUNK:
                body = f.read(length)
                _, _, size, crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
                at = _CHUNK_HEAD.size
                compression = body[at:at + clen].decode()
                (n,) = struct.unpack_from("<Q", body, at + clen)
                data = body[at + clen + 8:at + clen + 8 + n]
                if crc == 0:
                    records = decompress_chunk(str(path), pos, compression, data, size, raw="",
                                               codecs=("zstd", "lz4"))
                    f.seek(pos + 9 + 24)
                    f.write(struct.pack("<I", zlib.crc32(records)))
                    filled += 1
            pos += 9 + length
