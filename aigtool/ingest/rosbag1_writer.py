"""Write records as a ROS 1 bag (:func:`write_ros1`); the reader is :mod:`aigtool.ingest.rosbag1`.

A bag v2.0 with lz4 chunks (``rosbags.rosbag1.Writer``; ``compression="bz2"`` gives ~2x smaller
files, ~5x slower to write). The messages are serialised by
:func:`aigtool.ingest.ros.encode.encode_records`.
"""

from __future__ import annotations

from pathlib import Path

from aigtool.config import Config
from aigtool.ingest.records import Record
from aigtool.ingest.ros.encode import encode_records, ros1_definition

ROS1_CALLERID = "/aigtool"


def write_ros1(records: list[Record], path: Path, cfg: Config, compression: str) -> None:
    """Write `records` (in time order) as a ROS 1 bag v2.0 at `path`, chunks `compression`.

    `compression` is ``lz4`` or ``bz2``; ``/tf_static`` is written latched.
    """
    from rosbags.rosbag1 import Writer

    writer = Writer(path)
    writer.set_compression({"lz4": Writer.CompressionFormat.LZ4,
                            "bz2": Writer.CompressionFormat.BZ2}[compression])
    conns: dict[str, object] = {}
    with writer:
        write = writer.write
        for out in encode_records(records, cfg, cdr=False):
            conn = conns.get(out.topic)
            if conn is None:
                text, md5 = ros1_definition(out.msgtype)
                latching = 1 if out.topic == cfg.topics.tf_static else None
                conn = conns[out.topic] = writer.add_connection(
                    out.topic, out.msgtype, msgdef=text, md5sum=md5, callerid=ROS1_CALLERID,
                    latching=latching)
            write(conn, out.t_ns, out.data)  # type: ignore[arg-type]
