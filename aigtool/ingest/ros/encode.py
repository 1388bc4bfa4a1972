"""ROS messages from records, for the log writers (:mod:`aigtool.ingest.writers`).

Every mapped type is serialised by hand as CDR (ROS 2) or ROS 1, byte for byte what rosbags'
serialisers write (tested), with one cached ``struct.Struct`` per frame id for the high-rate
types (:func:`encode_records`). Topics come from ``cfg.topics`` (:func:`topic_for`).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator, Sequence
from functools import cache, lru_cache
from typing import Any, NamedTuple

import numpy as np

from aigtool.config import Config
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    LaserScan,
    Odometry,
    PointCloud,
    Range,
    Record,
    Transform,
)
from aigtool.ingest.ros.names import (
    IMU,
    JOINT_STATE,
    LASER_SCAN,
    ODOMETRY,
    POINT_CLOUD2,
    RANGE,
    TF_MESSAGE,
    WRENCH_STAMPED,
)
from aigtool.ingest.ros.typestore import builtin_store
from aigtool.ingest.ros.wire import CDR_LE, D3, D4, NS, U32
from aigtool.sensors import BY_NAME, RADIATION_INFRARED

_HDR2_PACK = struct.Struct("<iII").pack
_HDR1_PACK = struct.Struct("<IIII").pack


def _cdr_pad(out: bytearray, align: int) -> None:
    # CDR aligns relative to the end of the 4-byte encapsulation header.
    out += b"\0" * ((4 - len(out)) & (align - 1))


def _stamp_parts(t_ns: int, cdr: bool = True) -> tuple[int, int]:
    """Return (sec, nsec) of a time; ValueError beyond ROS time (int32 / uint32 seconds)."""
    sec, nsec = divmod(int(t_ns), NS)
    lo, hi = (-(2**31), 2**31 - 1) if cdr else (0, 2**32 - 1)
    if not lo <= sec <= hi:
        kind = "ROS 2 (int32 seconds)" if cdr else "ROS 1 (uint32 seconds)"
        raise ValueError(f"t_ns = {t_ns} is outside the time range of {kind}")
    return sec, nsec


def _cdr_begin(t_ns: int, frame: str) -> bytearray:
    sec, nsec = _stamp_parts(t_ns, True)
    fb = frame.encode()
    out = bytearray(CDR_LE)
    out += _HDR2_PACK(sec, nsec, len(fb) + 1)
    out += fb
    out += b"\0"
    return out


def _ros1_begin(t_ns: int, frame: str) -> bytearray:
    sec, nsec = _stamp_parts(t_ns, False)
    fb = frame.encode()
    out = bytearray(_HDR1_PACK(0, sec, nsec, len(fb)))
    out += fb
    return out


@lru_cache(maxsize=64)
def _names_block(names: tuple[str, ...], cdr: bool) -> bytes:
    # Position-independent: the block starts 4-aligned and each string pads to 4 within it.
    out = bytearray()
    for n in names:
        b = n.encode()
        if cdr:
            out += b"\0" * ((-len(out)) & 3)
            out += U32.pack(len(b) + 1) + b + b"\0"
        else:
            out += U32.pack(len(b)) + b
    return bytes(out)


@lru_cache(maxsize=1024)
def _fixed_layout(kind: str, frame: str, cdr: bool, names: tuple[str, ...] = (),
                  n_values: int = 0) -> tuple[struct.Struct, bytes, bytes]:
    """Return (Struct, frame id bytes, names block) of a message of fixed layout.

    The layout of these messages depends only on the frame id (and, for JointState, the joint
    names and their number), so one cached Struct writes a whole message in one ``pack`` call:
    header stamp, frame id, CDR padding, values. `kind` is ``wrench`` (6 float64), ``range``
    (uint8 + 4 float32), ``imu`` (37 float64) or ``joints`` (`names`, `n_values` float64
    positions, empty velocity and effort).
    """
    fb = frame.encode() + (b"\0" if cdr else b"")
    fmt = ["<4siII" if cdr else "<IIII", f"{len(fb)}s"]
    size = (4 if cdr else 0) + 12 + len(fb)
    block = b""

    def pad(align: int) -> None:
        nonlocal size
        p = (4 - size) & (align - 1) if cdr else 0
        if p:
            fmt.append(f"{p}x")
            size += p

    if kind == "wrench":
        pad(8)
        fmt.append("6d")
    elif kind == "range":
        fmt.append("B")
        size += 1
        pad(4)
        fmt.append("4f")
    elif kind == "imu":
        pad(8)
        fmt.append("37d")
    else:  # joints
        block = _names_block(names, cdr)
        pad(4)
        fmt.append(f"I{len(block)}s")
        size += 4 + len(block)
        pad(4)
        fmt.append("I")
        size += 4
        if n_values:
            pad(8)
        fmt.append(f"{n_values}d")
        size += 8 * n_values
        pad(4)
        fmt.append("II")  # empty velocity and effort
    return struct.Struct("".join(fmt)), fb, block


def _enc_fixed(kind: str, t_ns: int, frame: str, values: Sequence[float], cdr: bool,
               head: tuple[int, ...] = ()) -> bytes:
    st, fb, _ = _fixed_layout(kind, frame, cdr)
    sec, nsec = _stamp_parts(t_ns, cdr)
    return st.pack(CDR_LE if cdr else 0, sec, nsec, len(fb), fb, *head, *values)


def _enc_joint_state(rec: JointState, cdr: bool) -> bytes:
    names = tuple(rec.names)
    pos = rec.position_rad.tolist()
    st, fb, block = _fixed_layout("joints", "", cdr, names, len(pos))
    sec, nsec = _stamp_parts(rec.t_ns, cdr)
    return st.pack(CDR_LE if cdr else 0, sec, nsec, len(fb), fb, len(names), block, len(pos),
                   *pos, 0, 0)


def _enc_wrench(rec: FootForce, cdr: bool) -> bytes:
    f = rec.force_n
    return _enc_fixed("wrench", rec.t_ns, f"{rec.leg}_foot",
                      (float(f[0]), float(f[1]), float(f[2]), 0.0, 0.0, 0.0), cdr)


def _enc_range(rec: Range, cdr: bool) -> bytes:
    # Both head sensors are light-based: the laser's beam and the IR diode.
    return _enc_fixed("range", rec.t_ns, rec.frame_id,
                      (rec.field_of_view_rad, rec.min_range_m, rec.max_range_m, rec.range_m),
                      cdr, (RADIATION_INFRARED,))


_IMU_COV0 = (0.0,) * 9
_IMU_NO_ORIENTATION = (-1.0,) + (0.0,) * 8


def _enc_imu(rec: Imu, cdr: bool) -> bytes:
    if rec.orientation_xyzw is None:
        q: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
        ocov = _IMU_NO_ORIENTATION
    else:
        q = tuple(float(x) for x in rec.orientation_xyzw)
        ocov = _IMU_COV0
    w, a = rec.angular_velocity_rps, rec.linear_acceleration_mps2
    vals = (*q, *ocov, float(w[0]), float(w[1]), float(w[2]), *_IMU_COV0,
            float(a[0]), float(a[1]), float(a[2]), *_IMU_COV0)
    return _enc_fixed("imu", rec.t_ns, rec.frame_id, vals, cdr)


def _enc_string(out: bytearray, s: str, cdr: bool) -> None:
    b = s.encode()
    if cdr:
        _cdr_pad(out, 4)
        out += U32.pack(len(b) + 1) + b + b"\0"
    else:
        out += U32.pack(len(b)) + b


def _enc_tf(recs: Sequence[Transform], cdr: bool) -> bytes:
    out = bytearray(CDR_LE) if cdr else bytearray()
    out += U32.pack(len(recs))
    for rec in recs:
        sec, nsec = _stamp_parts(rec.t_ns, cdr)
        if cdr:
            _cdr_pad(out, 4)
            out += struct.pack("<iI", sec, nsec)
        else:
            out += struct.pack("<III", 0, sec, nsec)
        _enc_string(out, rec.parent, cdr)
        _enc_string(out, rec.child, cdr)
        if cdr:
            _cdr_pad(out, 8)
        out += D3.pack(*(float(x) for x in rec.translation_m))
        out += D4.pack(*(float(x) for x in rec.rotation_xyzw))
    return bytes(out)


def _enc_odometry(rec: Odometry, cdr: bool) -> bytes:
    out = _cdr_begin(rec.t_ns, rec.parent) if cdr else _ros1_begin(rec.t_ns, rec.parent)
    _enc_string(out, rec.child, cdr)
    if cdr:
        _cdr_pad(out, 8)
    out += D3.pack(*(float(x) for x in rec.position_m))
    out += D4.pack(*(float(x) for x in rec.orientation_xyzw))
    out += b"\0" * (36 * 8)  # pose covariance
    out += b"\0" * (6 * 8)  # twist
    out += b"\0" * (36 * 8)  # twist covariance
    return bytes(out)


def _enc_laser_scan(rec: LaserScan, cdr: bool) -> bytes:
    n = len(rec.ranges_m)
    angle_max = rec.angle_min_rad + rec.angle_increment_rad * max(n - 1, 0)
    out = _cdr_begin(rec.t_ns, rec.frame_id) if cdr else _ros1_begin(rec.t_ns, rec.frame_id)
    if cdr:
        _cdr_pad(out, 4)
    out += struct.pack("<7f", rec.angle_min_rad, angle_max, rec.angle_increment_rad, 0.0, 0.0,
                       rec.range_min_m, rec.range_max_m)
    out += U32.pack(n)
    out += np.ascontiguousarray(rec.ranges_m, dtype="<f4").tobytes()
    if cdr:
        _cdr_pad(out, 4)
    out += U32.pack(0)  # no intensities
    return bytes(out)


def _enc_point_cloud(rec: PointCloud, cdr: bool) -> bytes:
    pts = np.ascontiguousarray(rec.points_m, dtype="<f4").reshape(-1, 3)
    n = pts.shape[0]
    out = _cdr_begin(rec.t_ns, rec.frame_id) if cdr else _ros1_begin(rec.t_ns, rec.frame_id)
    if cdr:
        _cdr_pad(out, 4)
    out += struct.pack("<II", 1, n)  # height, width
    out += U32.pack(3)
    for i, name in enumerate("xyz"):
        _enc_string(out, name, cdr)
        if cdr:
            _cdr_pad(out, 4)
        out += struct.pack("<IBI", 4 * i, 7, 1) if not cdr else (
            U32.pack(4 * i) + bytes((7,)) + b"\0\0\0" + U32.pack(1))
    out.append(0)  # is_bigendian
    if cdr:
        _cdr_pad(out, 4)
    out += struct.pack("<II", 12, 12 * n)  # point_step, row_step
    out += U32.pack(12 * n)
    out += pts.tobytes()
    out.append(1)  # is_dense
    return bytes(out)


class Outgoing(NamedTuple):
    """One message to write: topic, normalised type, log time and the serialised bytes."""

    topic: str
    msgtype: str
    t_ns: int
    data: bytes


def range_topic(sensor: str, cfg: Config) -> str:
    """Return the topic of a Range record of sensor kind `sensor`: the kind's topic key.

    Raises
    ------
    ValueError
        `sensor` is no sensor kind read from sensor_msgs/Range (:mod:`aigtool.sensors`).
    """
    kind = BY_NAME.get(sensor)
    if kind is None or RANGE not in kind.msgtypes or not kind.topic_key:
        ranges = [s for s, k in BY_NAME.items() if RANGE in k.msgtypes and k.topic_key]
        raise ValueError(f"Range sensor {sensor!r} is none of {', '.join(ranges)}")
    return kind.topic(cfg)


def topic_for(rec: Record, cfg: Config) -> tuple[str, str]:
    """Return (topic, normalised message type) a record is written to, from ``cfg.topics``.

    Raises
    ------
    TypeError
        For a record type that has no ROS message (ScanRequest).
    """
    tp = cfg.topics
    if isinstance(rec, JointState):
        return tp.joint_states, JOINT_STATE
    if isinstance(rec, FootForce):
        return tp.foot_wrench.replace("{leg}", rec.leg), WRENCH_STAMPED
    if isinstance(rec, Range):
        return range_topic(rec.sensor, cfg), RANGE
    if isinstance(rec, Imu):
        return tp.imu, IMU
    if isinstance(rec, Transform):
        return (tp.tf_static if rec.static else tp.tf), TF_MESSAGE
    if isinstance(rec, Odometry):
        return tp.odometry, ODOMETRY
    if isinstance(rec, LaserScan):
        return tp.scan, LASER_SCAN
    if isinstance(rec, PointCloud):
        return tp.points, POINT_CLOUD2
    raise TypeError(f"{type(rec).__name__} records have no ROS message")


_ENCODERS: dict[type, Callable[[Any, bool], bytes]] = {
    JointState: _enc_joint_state, FootForce: _enc_wrench, Range: _enc_range, Imu: _enc_imu,
    Odometry: _enc_odometry, LaserScan: _enc_laser_scan, PointCloud: _enc_point_cloud,
}


def encode_records(records: Sequence[Record], cfg: Config, *, cdr: bool) -> Iterator[Outgoing]:
    """Return an iterator over the ROS messages of `records`, serialised as CDR or ROS 1.

    Records a ROS log cannot carry (ScanRequest: a host-to-robot command) are skipped.
    Consecutive Transform records of one time and one kind (static or not) become one
    TFMessage, as a tf2 broadcaster sends them. ``header.stamp`` is the record's ``t_ns``, and
    so is the log time.
    """
    topics: dict[tuple[type, str], tuple[str, str]] = {}
    n = len(records)
    i = 0
    while i < n:
        rec = records[i]
        cls = type(rec)
        if cls is Transform:
            j = i + 1
            while (j < n and type(records[j]) is Transform and records[j].t_ns == rec.t_ns
                   and records[j].static == rec.static):  # type: ignore[union-attr]
                j += 1
            topic, msgtype = topic_for(rec, cfg)
            yield Outgoing(topic, msgtype, rec.t_ns,
                           _enc_tf(records[i:j], cdr))  # type: ignore[arg-type]
            i = j
            continue
        i += 1
        enc = _ENCODERS.get(cls)
        if enc is None:
            continue
        # The topic depends on the type and, for feet and ranges, the leg or sensor.
        sub = rec.leg if cls is FootForce else rec.sensor if cls is Range else ""  # type: ignore[union-attr]
        tk = topics.get((cls, sub))
        if tk is None:
            tk = topics[(cls, sub)] = topic_for(rec, cfg)
        yield Outgoing(tk[0], tk[1], rec.t_ns, enc(rec, cdr))


@cache
def ros2_definition(msgtype: str) -> tuple[str, str]:
    """Return (ros2msg definition text with dependencies, RIHS01 hash) of a standard type.

    The text is the concatenated form rosbag2 and MCAP writers store: the type's fields, then
    each dependency after a line of 80 ``=`` and ``MSG: pkg/Type`` (ROS 2 Humble definitions).
    """
    store = builtin_store(2)
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text, store.hash_rihs01(msgtype)


@cache
def ros1_definition(msgtype: str) -> tuple[str, str]:
    """Return (ROS 1 message definition with dependencies, md5sum) of a standard type."""
    text, md5 = builtin_store(1).generate_msgdef(msgtype)
    return text, md5
