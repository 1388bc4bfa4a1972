"""Write records as an MCAP file (:func:`write_mcap`); the reader is :mod:`aigtool.ingest.mcapfile`.

A plain MCAP file, profile ros2: CDR messages, ros2msg schemas holding the full definitions
with their dependencies (the concatenated form rosbag2 writes), zstd chunks of 1 MiB, message
and chunk indexes, statistics and summary offsets (``mcap.writer.Writer``). The header names
aigtool's version as the writer.
"""

from __future__ import annotations

from pathlib import Path

from aigtool import __version__
from aigtool.config import Config
from aigtool.ingest.records import Record
from aigtool.ingest.ros.encode import encode_records, ros2_definition
from aigtool.ingest.rosbag2_writer import qos_yaml, tf_static_qos

MCAP_CHUNK_BYTES = 1 << 20


def write_mcap(records: list[Record], path: Path, cfg: Config) -> None:
    """Write `records` (in time order) as an MCAP file at `path` (profile ros2, zstd chunks).

    The file must not exist (it is opened with ``"xb"``).
    """
    from mcap.writer import CompressionType, IndexType, Writer

    static_topic = cfg.topics.tf_static
    with open(path, "xb") as f:
        w = Writer(f, chunk_size=MCAP_CHUNK_BYTES, compression=CompressionType.ZSTD,
                   index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                   use_chunking=True, use_statistics=True, use_summary_offsets=True,
                   enable_crcs=True)
        w.start(profile="ros2", library=f"aigtool {__version__}")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        seq: dict[int, int] = {}
        for out in encode_records(records, cfg, cdr=True):
            cid = channels.get(out.topic)
            if cid is None:
                sid = schemas.get(out.msgtype)
                if sid is None:
                    text, _ = ros2_definition(out.msgtype)
                    sid = schemas[out.msgtype] = w.register_schema(out.msgtype, "ros2msg",
                                                                   text.encode())
                meta = ({"offered_qos_profiles": qos_yaml(tf_static_qos())}
                        if out.topic == static_topic else {})
                cid = channels[out.topic] = w.register_channel(out.topic, "cdr", sid, meta)
                seq[cid] = 0
            w.add_message(cid, log_time=out.t_ns, data=out.data, publish_time=out.t_ns,
                          sequence=seq[cid])
            seq[cid] += 1
        w.finish()
