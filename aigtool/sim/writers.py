"""Write records as a log: MCAP, rosbag2, ROS 1 bag or serial capture (:func:`write_log`).

The simulator writes its logs with these; every format reads back with aigtool's readers and
with the reference libraries (rosbags, mcap + mcap_ros2, the serial codec) to the same values.

- ``mcap``: a plain MCAP file, profile ros2: CDR messages, ros2msg schemas holding the full
  definitions with their dependencies (the concatenated form rosbag2 writes), zstd chunks of
  1 MiB, message and chunk indexes, statistics and summary offsets (``mcap.writer.Writer``).
- ``ros2``: a rosbag2 folder (metadata.yaml version 9) with mcap storage and zstd chunk
  compression (``rosbags.rosbag2.Writer``, ``CompressionMode.STORAGE``): the smallest of the
  rosbag2 layouts, and one file.
- ``ros1``: a ROS 1 bag v2.0 with lz4 chunks (``rosbags.rosbag1.Writer``; ``compression="bz2"``
  gives ~2x smaller files, ~5x slower to write).
- ``serial``: the bytes of :func:`aigtool.ingest.serial.encode_records`.

Topics come from ``cfg.topics``, frame ids from the records (a foot's wrench frame is
``{leg}_foot``); header.stamp and log time are both the record's ``t_ns``. The messages of the
high-rate types are serialised by hand (:func:`aigtool.ingest.ros_messages.encode_records`).
Output bytes depend only on the records, the config and the library versions: no wall clock,
host name or random id is written (the MCAP header names aigtool's version as the writer).
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from aigtool import __version__
from aigtool.config import LEG_NAMES, Config
from aigtool.errors import OutputError
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    LaserScan,
    Odometry,
    PointCloud,
    Range,
    Record,
    ScanRequest,
    Transform,
)
from aigtool.ingest.ros_messages import encode_records, ros1_definition, ros2_definition

FORMATS: tuple[str, ...] = ("mcap", "ros2", "ros1", "serial")

MCAP_CHUNK_BYTES = 1 << 20
ROS1_CALLERID = "/aigtool"

# Durations rosbag2 writes for "infinite" in QoS profiles.
_INFINITE = (9223372036, 854775807)

# What the serial line carries; the rest (TF, odometry, scans, clouds) has no frame type.
_SERIAL_TYPES = (JointState, FootForce, Range, Imu, ScanRequest)


def _qos_tf_static() -> list[object]:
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


def _qos_yaml(qos: list[object]) -> str:
    from io import StringIO

    from rosbags.rosbag2.metadata import dump_qos_v9
    from ruamel.yaml import YAML

    stream = StringIO()
    yaml = YAML(typ="safe", pure=True)
    yaml.default_flow_style = False
    yaml.dump(dump_qos_v9(qos), stream)  # type: ignore[arg-type]
    return stream.getvalue().strip()


def _in_time_order(records: Sequence[Record]) -> list[Record]:
    recs = list(records)
    for i in range(1, len(recs)):
        if recs[i].t_ns < recs[i - 1].t_ns:
            # Stable: records of one time keep their order (a range's head angles stay first).
            return sorted(recs, key=lambda r: r.t_ns)
    return recs


def _write_mcap(records: list[Record], path: Path, cfg: Config) -> None:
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
                meta = ({"offered_qos_profiles": _qos_yaml(_qos_tf_static())}
                        if out.topic == static_topic else {})
                cid = channels[out.topic] = w.register_channel(out.topic, "cdr", sid, meta)
                seq[cid] = 0
            w.add_message(cid, log_time=out.t_ns, data=out.data, publish_time=out.t_ns,
                          sequence=seq[cid])
            seq[cid] += 1
        w.finish()


def _write_ros2(records: list[Record], path: Path, cfg: Config) -> None:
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
                qos = _qos_tf_static() if out.topic == cfg.topics.tf_static else []
                conn = conns[out.topic] = writer.add_connection(
                    out.topic, out.msgtype, msgdef=text, rihs01=rihs01,
                    offered_qos_profiles=qos)  # type: ignore[arg-type]
            write(conn, out.t_ns, out.data)  # type: ignore[arg-type]


def _write_ros1(records: list[Record], path: Path, cfg: Config, compression: str) -> None:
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


def _write_serial(records: list[Record], path: Path, cfg: Config) -> None:
    from aigtool.ingest.serial import encode_records as encode_serial

    data = encode_serial([r for r in records if isinstance(r, _SERIAL_TYPES)])
    with open(path, "xb") as f:
        f.write(data)


_WRITERS: dict[str, Callable[[list[Record], Path, Config], None]] = {
    "mcap": _write_mcap,
    "ros2": _write_ros2,
    "ros1": lambda recs, path, cfg: _write_ros1(recs, path, cfg, "lz4"),
    "serial": _write_serial,
}


def write_log(records: Iterable[Record], path: str | Path, fmt: str, *, cfg: Config,
              compression: str | None = None) -> Path:
    """Write `records` as a log of format `fmt` at `path`; return the path written.

    Parameters
    ----------
    records : iterable of Record
        In time order (records out of order are stably sorted by ``t_ns``).
    path : str or Path
        The file (``mcap``, ``ros1``, ``serial``) or folder (``ros2``) to create; it must not
        exist.
    fmt : str
        ``mcap``, ``ros2``, ``ros1`` or ``serial``.
    cfg : Config
        Topic names (``cfg.topics``).
    compression : str, optional
        ROS 1 only: ``lz4`` (default) or ``bz2``.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    OutputError
        `path` exists, or cannot be written (nothing partial is left behind).
    ValueError
        Unknown `fmt` or `compression`, or records the format cannot carry in that order (the
        serial codec's grouping rules).

    Notes
    -----
    ROS formats skip ScanRequest records (a host-to-robot command has no standard message);
    the serial format skips Transform, Odometry, LaserScan and PointCloud records.
    """
    if fmt not in _WRITERS:
        raise ValueError(f"write_log: unknown format {fmt!r}; expected one of "
                         f"{', '.join(FORMATS)}")
    if compression is not None and (fmt != "ros1" or compression not in ("lz4", "bz2")):
        raise ValueError(f"write_log: compression {compression!r} is not an option of format "
                         f"{fmt!r} (ros1 takes lz4 or bz2)")
    p = Path(path)
    if p.exists() or p.is_symlink():
        raise OutputError(f"{p}: exists already; not overwriting it")
    recs = _in_time_order(list(records))
    try:
        if fmt == "ros1" and compression is not None:
            _write_ros1(recs, p, cfg, compression)
        else:
            _WRITERS[fmt](recs, p, cfg)
    except BaseException as exc:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        elif p.exists():
            p.unlink()
        if isinstance(exc, OSError):
            raise OutputError(f"{p}: cannot write: {exc.strerror or exc}") from None
        if type(exc).__name__ == "WriterError":
            raise OutputError(f"{p}: cannot write: {exc}") from None
        raise
    return p


# ---------------------------------------------------------------- a synthetic stream

_JOINTS = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in ("coxa", "femur", "tibia")) + (
    "head_pan", "head_tilt")


def _f32(x: float) -> float:
    return float(np.float32(x))


def synthetic_records(duration_s: float, *, t0_ns: int = 1_000_000_000,
                      with_pose: bool = True, extras: bool = True) -> list[Record]:
    """Return a deterministic stream of every record type at LAURON's rates, in time order.

    For tests and benchmarks of the log formats, not a simulation: values are smooth functions
    of time chosen to survive every format exactly (float32 where a message stores float32,
    serial quantisation aside). Rates: joint encoders (20 joints), foot forces (6 legs) and IMU
    50 Hz, laser 100 Hz, IR 10 Hz; /tf_static at the start; with `with_pose` /tf odom ->
    base_link 50 Hz; with `extras` odometry 10 Hz, a LaserScan and a PointCloud at 1 Hz and a
    ScanRequest every 10 s.

    Parameters
    ----------
    duration_s : float
        Length of the stream, seconds.
    t0_ns : int
        Time of the first record, ns.
    with_pose, extras : bool
        Include /tf, and the low-rate extra types.
    """
    out: list[tuple[int, int, Record]] = []
    step_ns = 10_000_000  # 100 Hz base tick
    n = int(round(duration_s * 100))
    out.append((t0_ns, 0, Transform(t0_ns, "base_link", "imu_link",
                                    np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 0.0, 1.0]),
                                    True)))
    out.append((t0_ns, 1, Transform(t0_ns, "base_link", "head_base",
                                    np.array([0.3, 0.0, 0.06]), np.array([0.0, 0.0, 0.0, 1.0]),
                                    True)))
    order = 2
    for k in range(n):
        t = t0_ns + k * step_ns
        s = k * 0.01
        if k % 2 == 0:
            pos = np.array([0.3 * math.sin(s + 0.1 * j) for j in range(20)])
            out.append((t, order, JointState(t, _JOINTS, pos)))
            for i, leg in enumerate(LEG_NAMES):
                f = 40.0 + 30.0 * math.sin(s * 3 + i)
                out.append((t, order + 1 + i, FootForce(t, leg, np.array([0.5, -0.25, f]))))
            out.append((t, order + 7, Imu(t, "imu_link", None,
                                          np.array([0.01 * math.sin(s), 0.02, -0.01]),
                                          np.array([0.1, -0.2, 9.81 + 0.05 * math.cos(s)]))))
            if with_pose:
                out.append((t, order + 8, Transform(t, "odom", "base_link",
                                                    np.array([0.05 * s, 0.0, 0.15]),
                                                    np.array([0.0, 0.0, math.sin(s / 20),
                                                              math.cos(s / 20)]))))
        out.append((t, order + 9, Range(t, "laser", "laser_link", _f32(0.4 + 0.1 * math.sin(s)),
                                        _f32(0.2), _f32(5.0), _f32(0.002))))
        if k % 10 == 5:
            out.append((t, order + 10, Range(t, "ir", "ir_link", _f32(0.3 + 0.05 * math.sin(s)),
                                             _f32(0.1), _f32(0.8), _f32(0.05))))
        if extras and k % 10 == 3:
            out.append((t, order + 11, Odometry(t, "odom", "base_link",
                                                np.array([0.05 * s, 0.01, 0.15]),
                                                np.array([0.0, 0.0, 0.0, 1.0]))))
        if extras and k % 100 == 50:
            ranges = np.array([_f32(1.0 + 0.01 * j) for j in range(60)])
            ranges[7] = math.inf
            out.append((t, order + 12, LaserScan(t, "scan_link", _f32(-1.0), _f32(2.0 / 59),
                                                 _f32(0.1), _f32(30.0), ranges)))
            pts = np.array([[_f32(0.5 + 0.01 * j), _f32(-0.2), _f32(0.01 * j)]
                            for j in range(40)])
            out.append((t, order + 13, PointCloud(t, "cloud_link", pts)))
        if extras and k % 1000 == 999:
            out.append((t, order + 14, ScanRequest(t, np.array([0.5, 0.25]), 0.3)))
        order += 15
    return [r for _, _, r in sorted(out, key=lambda x: (x[0], x[1]))]
