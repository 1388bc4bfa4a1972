"""ROS messages <-> Records, for ROS 1 and ROS 2; the shared base of the ROS log readers.

Mapping (ROS 1 and ROS 2 names; the full rules are in docs/formats.md):

=====================================  ==========================================================
sensor_msgs/JointState                 JointState (positions only)
geometry_msgs/WrenchStamped            FootForce; leg from the topic (``topics.foot_wrench`` with
                                       ``{leg}``), else from frame_id ``{leg}_foot``
sensor_msgs/Range                      Range; ``laser`` on ``topics.laser``, ``ir`` on
                                       ``topics.ir``, elsewhere ``ir`` if radiation_type is
                                       INFRARED (1); ULTRASOUND elsewhere is not used
sensor_msgs/Imu                        Imu; orientation None when orientation_covariance[0] == -1
tf2_msgs/TFMessage, tf/tfMessage       Transform, one per entry; static on ``topics.tf_static``
nav_msgs/Odometry                      Odometry
sensor_msgs/LaserScan                  LaserScan
sensor_msgs/MultiEchoLaserScan         LaserScan of the first echo (NaN where a beam has none)
sensor_msgs/PointCloud2                PointCloud from the x, y, z fields (any numeric type,
                                       offset, endianness; points with a non-finite coordinate
                                       are dropped)
=====================================  ==========================================================

``t_ns`` is the header stamp when it is non-zero, else the log time. Frame ids lose a leading
``/`` (tf2 forbids it; old ROS 1 logs carry it).

Decoding: the high-rate types (JointState, WrenchStamped, Range, Imu), and TFMessage, Odometry,
LaserScan and MultiEchoLaserScan, have hand-written decoders for little-endian CDR (ROS 2) and
ROS 1 serialisation (``struct.unpack_from`` at fixed offsets), used when the log's definition
of the type is the standard one. PointCloud2, big-endian CDR and non-standard definitions go
through rosbags' generated deserialisers, with a typestore built from the definitions the log
carries, or rosbags' built-in types when it carries none (:class:`TypeResolver`).

Encoding (for :mod:`aigtool.sim.writers`): every mapped type is serialised by hand, byte for
byte what rosbags' serialisers write (tested), with one cached ``struct.Struct`` per frame id
for the high-rate types.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
from abc import abstractmethod
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cache, lru_cache, partial
from itertools import islice
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from aigtool import __version__
from aigtool.config import LEG_NAMES, Config
from aigtool.ingest.log import LogReader, TopicInfo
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

# ---------------------------------------------------------------- type names

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
RANGE = "sensor_msgs/msg/Range"
IMU = "sensor_msgs/msg/Imu"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF1_MESSAGE = "tf/msg/tfMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
MULTI_ECHO = "sensor_msgs/msg/MultiEchoLaserScan"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"

#: message type -> Record type it maps to
MAPPED_TYPES: dict[str, str] = {
    JOINT_STATE: "JointState", WRENCH_STAMPED: "FootForce", RANGE: "Range", IMU: "Imu",
    TF_MESSAGE: "Transform", TF1_MESSAGE: "Transform", ODOMETRY: "Odometry",
    LASER_SCAN: "LaserScan", MULTI_ECHO: "LaserScan", POINT_CLOUD2: "PointCloud",
}

#: types with hand-written decoders (the high-rate sensors, and the types whose generic
#: decoding is slow: TF at body-pose rate, odometry, and scans with one object per beam)
FAST_TYPES = frozenset({JOINT_STATE, WRENCH_STAMPED, RANGE, IMU, TF_MESSAGE, TF1_MESSAGE,
                        ODOMETRY, LASER_SCAN, MULTI_ECHO})

# tf/tfMessage (ROS 1) has the layout of tf2_msgs/TFMessage.
_LAYOUT_ALIASES = {TF1_MESSAGE: TF_MESSAGE}

RADIATION_ULTRASOUND = 0
RADIATION_INFRARED = 1

# tf2_msgs is not in rosbags' ROS 1 store; its definition is the same text in ROS 1 and 2.
_TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"


def normalize_msgtype(name: str) -> str:
    """Return a message type name in the ROS 2 spelling ``pkg/msg/Type``.

    ROS 1 names (``sensor_msgs/Imu``) get the ``msg`` part; ROS 2 names pass unchanged.
    """
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def ros1_msgtype(name: str) -> str:
    """Return a normalised type name in the ROS 1 spelling ``pkg/Type``."""
    parts = name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return name


def norm_topic(topic: str) -> str:
    """Return a topic with exactly one leading ``/`` (ROS 1 logs may have none)."""
    return "/" + topic.lstrip("/")


def norm_frame(frame_id: str) -> str:
    """Return a frame id without the leading ``/`` that old ROS 1 frames carry."""
    return frame_id[1:] if frame_id.startswith("/") else frame_id


# ---------------------------------------------------------------- topic classification

@dataclass(frozen=True)
class Usage:
    """What aigtool makes of one topic: the Record type and how, or why it ignores it."""

    record: str
    detail: str = ""
    reason: str = ""

    @property
    def text(self) -> str:
        """Return a short description: ``Range laser (by topic)``."""
        return f"{self.record} {self.detail}".strip() if self.record else ""


def foot_topic_regex(cfg: Config) -> re.Pattern[str]:
    """Return the regex matching ``topics.foot_wrench`` with ``{leg}`` as group ``leg``."""
    pattern = norm_topic(cfg.topics.foot_wrench)
    head, sep, tail = pattern.partition("{leg}")
    legs = "|".join(LEG_NAMES)
    if not sep:
        return re.compile(re.escape(pattern) + "$(?P<leg>)")
    return re.compile(re.escape(head) + f"(?P<leg>{legs})" + re.escape(tail) + "$")


_FOOT_FRAME = re.compile(r"^/?(?P<leg>" + "|".join(LEG_NAMES) + r")_foot$")


def classify(topic: str, msgtype: str, cfg: Config) -> Usage:
    """Return what aigtool makes of a topic of type `msgtype` (normalised) under `cfg`."""
    kind = MAPPED_TYPES.get(msgtype)
    if kind is None:
        return Usage("", reason=f"{msgtype or 'untyped'} is not a type aigtool maps")
    t = norm_topic(topic)
    if msgtype == WRENCH_STAMPED:
        m = foot_topic_regex(cfg).match(t)
        if m and m.group("leg"):
            return Usage(kind, f"{m.group('leg')} (by topic)")
        return Usage(kind, "(leg from frame_id '{leg}_foot')")
    if msgtype == RANGE:
        if t == norm_topic(cfg.topics.laser):
            return Usage(kind, "laser (by topic)")
        if t == norm_topic(cfg.topics.ir):
            return Usage(kind, "ir (by topic)")
        return Usage(kind, "ir (by radiation_type INFRARED)")
    if kind == "Transform":
        return Usage(kind, "(static)" if t == norm_topic(cfg.topics.tf_static) else "")
    if msgtype == MULTI_ECHO:
        return Usage(kind, "(first echo)")
    return Usage(kind)


# ---------------------------------------------------------------- fast decoders

class DecodeError(ValueError):
    """A message does not match the layout of its type (short, or lengths out of bounds)."""


_U32 = struct.Struct("<I")
_HDR2 = struct.Struct("<iII")  # CDR std_msgs/Header: sec, nanosec, frame_id length incl. NUL
_HDR1 = struct.Struct("<IIII")  # ROS 1 std_msgs/Header: seq, sec, nsec, frame_id length
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")
_F4 = struct.Struct("<4f")
_D37 = struct.Struct("<37d")  # Imu: orientation 4, cov 9, angular 3, cov 9, linear 3, cov 9
_D7 = struct.Struct("<7d")  # translation + rotation, position + orientation
_F7 = struct.Struct("<7f")  # LaserScan: angles, times, range limits
_STAMP2 = struct.Struct("<iI")
_STAMP1 = struct.Struct("<III")
_F32 = struct.Struct("<f")
_NS = 1_000_000_000

Decoder = Callable[[bytes, int], "Sequence[Record] | str"]
"""Decodes one message (bytes, log time ns) to records, or returns the reason it skips it."""


def _cdr_header(buf: bytes) -> tuple[int, str, int]:
    """Return (stamp ns, frame id, offset after the header) of a little-endian CDR message."""
    sec, nsec, n = _HDR2.unpack_from(buf, 4)
    end = 16 + n
    if n == 0 or end > len(buf):
        raise DecodeError(f"frame_id length {n} does not fit in {len(buf)} bytes")
    return sec * _NS + nsec, buf[16:end - 1].decode("utf-8", "replace"), end


def _ros1_header(buf: bytes) -> tuple[int, str, int]:
    """Return (stamp ns, frame id, offset after the header) of a ROS 1 message."""
    _seq, sec, nsec, n = _HDR1.unpack_from(buf, 0)
    end = 16 + n
    if end > len(buf):
        raise DecodeError(f"frame_id length {n} does not fit in {len(buf)} bytes")
    return sec * _NS + nsec, buf[16:end].decode("utf-8", "replace"), end


def _header_then_doubles(buf: bytes, cdr: bool) -> tuple[int, str, int]:
    """Return a std_msgs/Header's stamp and frame id, and the position of the float64 fields
    that follow it (CDR aligns them to 8 bytes of the payload after its 4-byte header)."""
    if cdr:
        stamp, frame, pos = _cdr_header(buf)
        return stamp, frame, pos + ((4 - pos) & 7)
    return _ros1_header(buf)


def _cdr_string(buf: bytes, pos: int) -> tuple[str, int]:
    pos += (4 - pos) & 3
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if n == 0 or end > len(buf):
        raise DecodeError(f"string length {n} at offset {pos} does not fit in {len(buf)} bytes")
    return buf[pos + 4:end - 1].decode("utf-8", "replace"), end


def _ros1_string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise DecodeError(f"string length {n} at offset {pos} does not fit in {len(buf)} bytes")
    return buf[pos + 4:end].decode("utf-8", "replace"), end


def _is_cdr_le(buf: bytes) -> bool:
    # Encapsulation header 00 01 = CDR little-endian; big-endian CDR goes the generic way.
    return len(buf) >= 4 and buf[0] == 0 and buf[1] == 1


def _little_endian_or(fast: Decoder, generic: Decoder) -> Decoder:
    """Return a decoder that runs `fast` on little-endian CDR and `generic` on anything else.

    The fast decoders read little-endian CDR only; big-endian CDR (legal, rare) goes to the
    rosbags deserialiser.
    """
    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        return fast(buf, log_ns) if _is_cdr_le(buf) else generic(buf, log_ns)

    return decode


def _f64_array(buf: bytes, count: int, offset: int) -> NDArray[np.float64]:
    if offset + 8 * count > len(buf):
        raise DecodeError(f"{count} float64 at offset {offset} overrun {len(buf)} bytes")
    return np.frombuffer(buf, "<f8", count, offset).astype(np.float64)


_NAME_BLOCKS_KEPT = 8
"""Distinct JointState names blocks of one count a decoder remembers (a bound for odd logs)."""


def _joint_state_layout(cdr: bool) -> Callable[[bytes], tuple[int, tuple[str, ...], int, int]]:
    """Return a function: JointState bytes -> (stamp, names, offset of the positions, count)."""
    # A topic carries few distinct names blocks (the legs' joints, the head's pan and tilt):
    # compare bytes with the blocks seen before (by name count), parse a new one once.
    known: dict[int, list[tuple[bytes, tuple[str, ...]]]] = {}

    def layout(buf: bytes) -> tuple[int, tuple[str, ...], int, int]:
        if cdr:
            stamp, _frame, pos = _cdr_header(buf)
            pos += (4 - pos) & 3
        else:
            stamp, _frame, pos = _ros1_header(buf)
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        names: tuple[str, ...] | None = None
        for block, cached in known.get(n, ()):
            if buf[pos:pos + len(block)] == block:
                pos += len(block)
                names = cached
                break
        if names is None:
            start = pos
            parsed = []
            for _ in range(n):
                if cdr:
                    pos += (4 - pos) & 3
                (ln,) = _U32.unpack_from(buf, pos)
                pos += 4
                end = pos + ln
                if end > len(buf):
                    raise DecodeError(f"joint name length {ln} overruns the message")
                parsed.append(buf[pos:end - 1 if cdr else end].decode("utf-8", "replace"))
                pos = end
            names = tuple(parsed)
            seen = known.setdefault(n, [])
            if len(seen) >= _NAME_BLOCKS_KEPT:
                seen.pop(0)
            seen.append((buf[start:pos], names))
        if cdr:
            pos += (4 - pos) & 3
        (m,) = _U32.unpack_from(buf, pos)
        pos += 4
        if cdr and m:
            pos += (4 - pos) & 7
        return stamp, names, pos, m

    return layout


def _joint_state_decoder(topic: str, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    layout = _joint_state_layout(cdr)

    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        stamp, names, pos, m = layout(buf)
        if m == 0:
            return "no joint positions"
        position = _f64_array(buf, m, pos)
        if m != len(names):
            k = min(m, len(names))
            names, position = names[:k], position[:k]
        return (JointState(stamp or log_ns, names, position, topic),)

    def head(buf: bytes) -> tuple[Any, int, int] | None:
        _stamp, names, pos, m = layout(buf)
        if m == 0:
            return None
        return names[:min(m, len(names))], pos, 8 * m

    def make(t: list[int], values: NDArray[np.uint8], names: tuple[str, ...]
             ) -> list[Record]:
        position = _readonly(values.view("<f8")[:, :len(names)])
        return [JointState(ti, names, p, topic) for ti, p in zip(t, position, strict=True)]

    return decode, BatchDecoder(cdr, head, make)


def _wrench_decoder(topic: str, leg: str | None, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    def layout(buf: bytes) -> tuple[int, str, int]:
        return _header_then_doubles(buf, cdr)

    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        stamp, frame, pos = layout(buf)
        the_leg = leg if leg is not None else _leg_from_frame(frame)
        if the_leg is None:
            return _bad_foot_frame(frame)
        force = np.array(_D3.unpack_from(buf, pos), dtype=np.float64)
        return (FootForce(stamp or log_ns, the_leg, force, topic),)

    def head(buf: bytes) -> tuple[Any, int, int] | None:
        _stamp, frame, pos = layout(buf)
        the_leg = leg if leg is not None else _leg_from_frame(frame)
        return None if the_leg is None else (the_leg, pos, 24)

    def make(t: list[int], values: NDArray[np.uint8], the_leg: str) -> list[Record]:
        force = _readonly(values.view("<f8"))
        return [FootForce(ti, the_leg, f, topic) for ti, f in zip(t, force, strict=True)]

    return decode, BatchDecoder(cdr, head, make)


def _leg_from_frame(frame: str) -> str | None:
    m = _FOOT_FRAME.match(frame)
    return m.group("leg") if m else None


def _bad_foot_frame(frame: str) -> str:
    return f"frame_id {frame!r} is not '{{leg}}_foot' and the topic is not a foot topic"


def _range_sensor(sensor: str | None, radiation: int) -> str | None:
    if sensor is not None:
        return sensor
    return "ir" if radiation == RADIATION_INFRARED else None


_ULTRASOUND_SKIP = "ULTRASOUND Range on a topic that is neither topics.laser nor topics.ir"


def _range_decoder(topic: str, sensor: str | None, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    def layout(buf: bytes) -> tuple[int, str, int, int]:
        if cdr:
            stamp, frame, pos = _cdr_header(buf)
            if pos >= len(buf):
                raise DecodeError("message ends before radiation_type")
            radiation = buf[pos]
            pos += 1
            pos += (4 - pos) & 3
        else:
            stamp, frame, pos = _ros1_header(buf)
            if pos >= len(buf):
                raise DecodeError("message ends before radiation_type")
            radiation = buf[pos]
            pos += 1
        return stamp, frame, radiation, pos

    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        stamp, frame, radiation, pos = layout(buf)
        fov, rmin, rmax, rng = _F4.unpack_from(buf, pos)
        kind = _range_sensor(sensor, radiation)
        if kind is None:
            return _ULTRASOUND_SKIP
        return (Range(stamp or log_ns, kind, norm_frame(frame), rng, rmin, rmax, fov, topic),)

    def head(buf: bytes) -> tuple[Any, int, int] | None:
        _stamp, frame, radiation, pos = layout(buf)
        kind = _range_sensor(sensor, radiation)
        return None if kind is None else ((kind, norm_frame(frame)), pos, 16)

    def make(t: list[int], values: NDArray[np.uint8], info: tuple[str, str]) -> list[Record]:
        kind, frame = info
        v = values.view("<f4")
        return [Range(ti, kind, frame, rng, rmin, rmax, fov, topic)
                for ti, fov, rmin, rmax, rng in zip(t, v[:, 0].tolist(), v[:, 1].tolist(),
                                                    v[:, 2].tolist(), v[:, 3].tolist(),
                                                    strict=True)]

    return decode, BatchDecoder(cdr, head, make)


def _imu_decoder(topic: str, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    def layout(buf: bytes) -> tuple[int, str, int]:
        return _header_then_doubles(buf, cdr)

    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        stamp, frame, pos = layout(buf)
        v = _D37.unpack_from(buf, pos)
        orientation = None if v[4] == -1.0 else np.array(v[0:4], dtype=np.float64)
        return (Imu(stamp or log_ns, norm_frame(frame), orientation,
                    np.array(v[13:16], dtype=np.float64), np.array(v[25:28], dtype=np.float64),
                    topic),)

    def head(buf: bytes) -> tuple[Any, int, int] | None:
        _stamp, frame, pos = layout(buf)
        return norm_frame(frame), pos, _D37.size

    def make(t: list[int], values: NDArray[np.uint8], frame: str) -> list[Record]:
        v = _readonly(values.view("<f8"))
        quat = [None if no else q for no, q in zip((v[:, 4] == -1.0).tolist(), v[:, 0:4],
                                                    strict=True)]
        return [Imu(ti, frame, q, w, a, topic)
                for ti, q, w, a in zip(t, quat, v[:, 13:16], v[:, 25:28], strict=True)]

    return decode, BatchDecoder(cdr, head, make)


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.flags.writeable = False
    return a


BATCH_MIN = 16
"""Messages of one connection (and one size) below which a block decodes them one by one."""


class BatchDecoder:
    """Decodes many messages of one connection at once, to what its decoder makes of each.

    Messages of one size whose bytes agree with the first one's everywhere but in the header
    stamp and the values (the frame id, the joint names, the counts and the padding, i.e.
    everything that decides the layout) have the first one's layout: the first message goes
    through the type's layout function, the values of all of them are read as one numpy
    array, and each record holds a read-only row of it. The records equal those of the
    one-by-one decoder; a message the batch does not take (another layout, a skip, bytes that
    do not decode) is left for the one-by-one decoder.

    Parameters
    ----------
    cdr : bool
        Little-endian CDR (the 4-byte encapsulation header must agree too) or ROS 1.
    head : callable
        ``head(buf) -> (info, offset of the values, their size in bytes)``, or None when the
        message is not one the batch makes (a skip); may raise on bytes that do not decode.
    make : callable
        ``make(stamps, values, info) -> records``: `values` is the (n, size) uint8 matrix of
        the values, `stamps` the record times (header stamp, else log time).
    """

    def __init__(self, cdr: bool,
                 head: Callable[[bytes], tuple[Any, int, int] | None],
                 make: Callable[[list[int], NDArray[np.uint8], Any], list[Record]]) -> None:
        self.cdr = cdr
        self.head = head
        self.make = make

    def __call__(self, datas: Sequence[bytes], log_ns: Sequence[int]
                 ) -> tuple[list[Record | None], int]:
        """Return the record of each message (None: not taken) and how many were taken."""
        out: list[Record | None] = [None] * len(datas)
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        taken = 0
        for size in np.unique(sizes).tolist():
            idx = np.flatnonzero(sizes == size)
            if len(idx) < BATCH_MIN:
                continue
            first = datas[int(idx[0])]
            if self.cdr and not _is_cdr_le(first):
                continue
            try:
                head = self.head(first)
            except Exception:  # noqa: BLE001 - the one-by-one decoder reports it
                head = None
            if head is None:
                continue
            info, at, n_bytes = head
            if at < 12 or at + n_bytes > size:
                continue
            rows = np.frombuffer(b"".join([datas[i] for i in idx.tolist()]),
                                 dtype=np.uint8).reshape(len(idx), size)
            same = (rows[:, 12:at] == rows[0, 12:at]).all(axis=1)
            if self.cdr:
                same &= (rows[:, :4] == rows[0, :4]).all(axis=1)
            if not same.all():
                idx, rows = idx[same], rows[same]
            stamps = np.ascontiguousarray(rows[:, 4:12]).view("<u4")
            sec = stamps[:, 0].view("<i4") if self.cdr else stamps[:, 0]
            t = sec.astype(np.int64) * _NS + stamps[:, 1].astype(np.int64)
            t = np.where(t != 0, t, np.asarray([log_ns[i] for i in idx.tolist()],
                                               dtype=np.int64))
            records = self.make(t.tolist(), np.ascontiguousarray(rows[:, at:at + n_bytes]),
                                info)
            for i, rec in zip(idx.tolist(), records, strict=True):
                out[i] = rec
            taken += len(records)
        return out, taken


def _tf_decoder(topic: str, static: bool, cdr: bool) -> Decoder:
    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        pos = 4 if cdr else 0  # after the CDR encapsulation header
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        out: list[Record] = []
        for _ in range(n):
            if cdr:
                pos += (4 - pos) & 3
                sec, nsec = _STAMP2.unpack_from(buf, pos)
                parent, pos = _cdr_string(buf, pos + 8)
                child, pos = _cdr_string(buf, pos)
                pos += (4 - pos) & 7
            else:
                _seq, sec, nsec = _STAMP1.unpack_from(buf, pos)
                parent, pos = _ros1_string(buf, pos + 12)
                child, pos = _ros1_string(buf, pos)
            v = _D7.unpack_from(buf, pos)
            pos += 56
            out.append(Transform(sec * _NS + nsec or log_ns, norm_frame(parent),
                                 norm_frame(child), np.array(v[0:3], dtype=np.float64),
                                 np.array(v[3:7], dtype=np.float64), static, topic))
        return out if out else "TFMessage without transforms"

    return decode


def _odometry_decoder(topic: str, cdr: bool) -> Decoder:
    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        if cdr:
            stamp, frame, pos = _cdr_header(buf)
            child, pos = _cdr_string(buf, pos)
            pos += (4 - pos) & 7
        else:
            stamp, frame, pos = _ros1_header(buf)
            child, pos = _ros1_string(buf, pos)
        v = _D7.unpack_from(buf, pos)
        return (Odometry(stamp or log_ns, norm_frame(frame), norm_frame(child),
                         np.array(v[0:3], dtype=np.float64), np.array(v[3:7], dtype=np.float64),
                         topic),)

    return decode


def _scan_decoder(topic: str, multi_echo: bool, cdr: bool) -> Decoder:
    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        if cdr:
            stamp, frame, pos = _cdr_header(buf)
            pos += (4 - pos) & 3
        else:
            stamp, frame, pos = _ros1_header(buf)
        amin, _amax, ainc, _tinc, _scan_time, rmin, rmax = _F7.unpack_from(buf, pos)
        pos += 28
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if not multi_echo:
            if pos + 4 * n > len(buf):
                raise DecodeError(f"{n} ranges at offset {pos} overrun {len(buf)} bytes")
            ranges = np.frombuffer(buf, "<f4", n, pos).astype(np.float64)
        else:
            first = [math.nan] * n
            unpack_u32, unpack_f32 = _U32.unpack_from, _F32.unpack_from
            for i in range(n):
                if cdr:
                    pos += (4 - pos) & 3
                (c,) = unpack_u32(buf, pos)
                if c:
                    first[i] = unpack_f32(buf, pos + 4)[0]
                pos += 4 + 4 * c
            if pos > len(buf):
                raise DecodeError(f"echoes overrun the message ({pos} of {len(buf)} bytes)")
            ranges = np.array(first, dtype=np.float64)
        return (LaserScan(stamp or log_ns, norm_frame(frame), amin, ainc, rmin, rmax, ranges,
                          topic),)

    return decode


# ---------------------------------------------------------------- generic (rosbags objects)

def _obj_stamp(header: Any, log_ns: int) -> int:
    t = int(header.stamp.sec) * _NS + int(header.stamp.nanosec)
    return t or log_ns


def _vec3(v: Any) -> NDArray[np.float64]:
    return np.array((v.x, v.y, v.z), dtype=np.float64)


def _quat(q: Any) -> NDArray[np.float64]:
    return np.array((q.x, q.y, q.z, q.w), dtype=np.float64)


POINTFIELD_DTYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4",
                                     7: "f4", 8: "f8"}


def cloud_points(fields: Sequence[tuple[str, int, int, int]], is_bigendian: bool,
                 point_step: int, row_step: int, height: int, width: int,
                 data: bytes | NDArray[np.uint8]) -> NDArray[np.float64]:
    """Return the x, y, z of a PointCloud2's points as float64, dropping non-finite points.

    Parameters
    ----------
    fields : sequence of (name, offset, datatype, count)
        The PointField entries; x, y and z must be present, of any PointField datatype.
    is_bigendian, point_step, row_step, height, width, data
        As in sensor_msgs/PointCloud2; rows may be padded (row_step > width * point_step).

    Returns
    -------
    ndarray, shape (N, 3), float64
        Points in the cloud's frame, metres.
    """
    by_name = {f[0]: f for f in fields}
    missing = [n for n in "xyz" if n not in by_name]
    if missing:
        raise DecodeError(f"PointCloud2 has no {'/'.join(missing)} field")
    order = ">" if is_bigendian else "<"
    names, formats, offsets = [], [], []
    for n in "xyz":
        _, off, dt, _count = by_name[n]
        code = POINTFIELD_DTYPES.get(int(dt))
        if code is None:
            raise DecodeError(f"PointCloud2 field {n} has unknown datatype {dt}")
        if off + np.dtype(code).itemsize > point_step:
            raise DecodeError(f"PointCloud2 field {n} at offset {off} exceeds point_step "
                              f"{point_step}")
        names.append(n)
        formats.append(order + code)
        offsets.append(int(off))
    n_points = height * width
    if n_points == 0:
        return np.zeros((0, 3), dtype=np.float64)
    raw = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else np.asarray(data)
    need = (height - 1) * row_step + width * point_step
    if row_step < width * point_step or raw.size < need:
        raise DecodeError(f"PointCloud2 data holds {raw.size} bytes, {height} x {width} points "
                          f"of {point_step} bytes (row_step {row_step}) need {need}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                      "itemsize": point_step})
    rows = np.ndarray((height, width), dtype=dtype, buffer=raw.data, strides=(row_step,
                                                                              point_step))
    pts = np.empty((n_points, 3), dtype=np.float64)
    flat = rows.reshape(-1)
    for i, n in enumerate(names):
        pts[:, i] = flat[n]
    keep = np.isfinite(pts).all(axis=1)
    return pts if keep.all() else pts[keep]


def record_from_object(msgtype: str, msg: Any, topic: str, log_ns: int, *,
                       leg: str | None = None, sensor: str | None = None,
                       static: bool = False) -> Sequence[Record] | str:
    """Return the records of one deserialised rosbags message, or the reason it is skipped.

    Parameters
    ----------
    msgtype : str
        Normalised type name (one of :data:`MAPPED_TYPES`).
    msg : object
        The message as rosbags deserialises it.
    topic : str
        The topic, stored as the records' ``source``.
    log_ns : int
        Log time, used when the header stamp is zero.
    leg, sensor, static
        What the topic decides (see :func:`classify`): the foot of a WrenchStamped topic, the
        sensor of a Range topic, whether TF is static.
    """
    if msgtype == JOINT_STATE:
        names = tuple(str(n) for n in msg.name)
        position = np.asarray(msg.position, dtype=np.float64)
        if position.size == 0:
            return "no joint positions"
        k = min(len(names), position.size)
        return (JointState(_obj_stamp(msg.header, log_ns), names[:k], position[:k].copy(),
                           topic),)
    if msgtype == WRENCH_STAMPED:
        the_leg = leg if leg is not None else _leg_from_frame(msg.header.frame_id)
        if the_leg is None:
            return _bad_foot_frame(msg.header.frame_id)
        return (FootForce(_obj_stamp(msg.header, log_ns), the_leg, _vec3(msg.wrench.force),
                          topic),)
    if msgtype == RANGE:
        kind = _range_sensor(sensor, int(msg.radiation_type))
        if kind is None:
            return _ULTRASOUND_SKIP
        return (Range(_obj_stamp(msg.header, log_ns), kind, norm_frame(msg.header.frame_id),
                      float(msg.range), float(msg.min_range), float(msg.max_range),
                      float(msg.field_of_view), topic),)
    if msgtype == IMU:
        cov = msg.orientation_covariance
        orientation = None if float(cov[0]) == -1.0 else _quat(msg.orientation)
        return (Imu(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                    orientation, _vec3(msg.angular_velocity), _vec3(msg.linear_acceleration),
                    topic),)
    if msgtype in (TF_MESSAGE, TF1_MESSAGE):
        out: list[Record] = []
        for tf in msg.transforms:
            tr = tf.transform
            out.append(Transform(_obj_stamp(tf.header, log_ns), norm_frame(tf.header.frame_id),
                                 norm_frame(tf.child_frame_id), _vec3(tr.translation),
                                 _quat(tr.rotation), static, topic))
        return out if out else "TFMessage without transforms"
    if msgtype == ODOMETRY:
        pose = msg.pose.pose
        return (Odometry(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                         norm_frame(msg.child_frame_id), _vec3(pose.position),
                         _quat(pose.orientation), topic),)
    if msgtype == LASER_SCAN:
        return (LaserScan(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                          float(msg.angle_min), float(msg.angle_increment),
                          float(msg.range_min), float(msg.range_max),
                          np.asarray(msg.ranges, dtype=np.float64).copy(), topic),)
    if msgtype == MULTI_ECHO:
        first = np.array([e.echoes[0] if len(e.echoes) else math.nan for e in msg.ranges],
                         dtype=np.float64)
        return (LaserScan(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                          float(msg.angle_min), float(msg.angle_increment),
                          float(msg.range_min), float(msg.range_max), first, topic),)
    if msgtype == POINT_CLOUD2:
        fields = [(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
        pts = cloud_points(fields, bool(msg.is_bigendian), int(msg.point_step),
                           int(msg.row_step), int(msg.height), int(msg.width), msg.data)
        return (PointCloud(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                           pts, topic),)
    return f"{msgtype} is not a type aigtool maps"


# ---------------------------------------------------------------- type stores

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
# import costs ~0.2 s; they are kept on disk per rosbags version, beside the gain tables of
# aigtool.rules (an optimisation only: any problem with the file means computing them again).
_DEFINITIONS_FORMAT = 1


def _definitions_path() -> Path | None:
    try:
        from importlib.metadata import version

        rosbags = version("rosbags")
    except Exception:  # noqa: BLE001 - no version to key the file by: no file
        return None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    name = f"ros-definitions-{__version__}-{_DEFINITIONS_FORMAT}-rosbags-{rosbags}.json"
    return Path(base) / "aigtool" / name


@cache
def _definitions() -> dict[str, Any]:
    path = _definitions_path()
    try:
        data = json.loads(path.read_text(encoding="utf-8")) if path is not None else {}
    except (OSError, ValueError):
        data = {}
    return data if isinstance(data, dict) else {}


def _remember_definition(key: str, value: Any) -> None:
    known = _definitions()
    known[key] = value
    path = _definitions_path()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(known, sort_keys=True), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only home must not stop a build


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
        from rosbags.typesys import get_types_from_idl, get_types_from_msg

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
            try:
                if fmt == "ros2idl" or definition.lstrip().startswith("=" * 80 + "\nIDL:"):
                    types = get_types_from_idl(definition)
                else:
                    types = get_types_from_msg(definition, msgtype)
                if msgtype not in types:
                    raise ValueError(f"the definition does not define {msgtype}")
            except Exception as exc:  # noqa: BLE001 - any parse failure means: not decodable
                problem = f"message definition in the log cannot be parsed: {_one_line(exc)}"
                if msgtype in builtin.fielddefs:
                    return Resolved(True, "built-in", problem, factory=lambda: builtin)
                return Resolved(False, "none", problem)
            standard = all(
                any(_LAYOUT_ALIASES.get(name, name) in store.fielddefs
                    and _same_fields(types[name],
                                     store.fielddefs[_LAYOUT_ALIASES.get(name, name)])
                    for store in _standard_stores(v))
                for name in types)
            return Resolved(standard, "log", factory=lambda: _store_from_types(types, v))
        if msgtype in builtin.fielddefs:
            return Resolved(True, "built-in", factory=lambda: builtin)
        return Resolved(False, "none", "no message definition in the log and not a standard type")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:200] if text else type(exc).__name__


# ---------------------------------------------------------------- connections and decoders

@dataclass(frozen=True)
class RosConnection:
    """One connection (ROS 1) or channel (MCAP) or topic row (rosbag2 sqlite3).

    Attributes
    ----------
    key : int
        The id the reader's raw message stream uses for it (unique within one log).
    topic, msgtype : str
        Topic and normalised type name.
    encoding : str
        ``cdr`` or ``ros1``; anything else is listed and ignored.
    definition, definition_format : str
        Definition text as stored in the log (``ros2msg``, ``ros2idl``, ``ros1msg``) or empty.
    digest : str
        ROS 1 md5sum or ROS 2 type hash, if the log has one.
    count : int
        Number of messages.
    """

    key: int
    topic: str
    msgtype: str
    encoding: str
    definition: str = ""
    definition_format: str = ""
    digest: str = ""
    count: int = 0


def make_decoder(conn: RosConnection, cfg: Config,
                 resolver: TypeResolver) -> tuple[Decoder | None, Usage, Resolved | None]:
    """Return the decoder of a connection, its usage, and how its type was resolved.

    The decoder is None when the topic is ignored; `usage.reason` then says why.
    """
    dec, _batch, usage, resolved = make_decoders(conn, cfg, resolver)
    return dec, usage, resolved


def make_decoders(conn: RosConnection, cfg: Config, resolver: TypeResolver
                  ) -> tuple[Decoder | None, BatchDecoder | None, Usage, Resolved | None]:
    """Return what :func:`make_decoder` does, and the connection's :class:`BatchDecoder`.

    The batch decoder is None unless the type has a fixed-layout fast decoder (JointState,
    WrenchStamped, Range, Imu) and the log's definition of it is the standard one.
    """
    usage = classify(conn.topic, conn.msgtype, cfg)
    if not usage.record:
        return None, None, usage, None
    if conn.encoding not in ("cdr", "ros1"):
        return None, None, Usage("", reason=f"message encoding {conn.encoding!r} is not CDR "
                                                "or ROS 1"), None
    cdr = conn.encoding == "cdr"
    resolved = resolver.resolve(conn.msgtype, conn.definition, conn.definition_format,
                                conn.digest if not cdr else "")
    if not resolved.decodable:
        return None, None, Usage("", reason=f"cannot decode: {resolved.problem}"), resolved

    t = norm_topic(conn.topic)
    leg: str | None = None
    sensor: str | None = None
    if conn.msgtype == WRENCH_STAMPED:
        m = foot_topic_regex(cfg).match(t)
        leg = m.group("leg") if m and m.group("leg") else None
    elif conn.msgtype == RANGE:
        if t == norm_topic(cfg.topics.laser):
            sensor = "laser"
        elif t == norm_topic(cfg.topics.ir):
            sensor = "ir"
    static = t == norm_topic(cfg.topics.tf_static)

    msgtype, topic = conn.msgtype, conn.topic

    def generic(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        store = resolved.store  # built on first use
        msg = store.deserialize_cdr(buf, msgtype) if cdr else store.deserialize_ros1(buf, msgtype)
        return record_from_object(msgtype, msg, topic, log_ns, leg=leg, sensor=sensor,
                                  static=static)

    if not resolved.standard or msgtype not in FAST_TYPES:
        return generic, None, usage, resolved
    batch: BatchDecoder | None = None
    if msgtype == JOINT_STATE:
        fast, batch = _joint_state_decoder(topic, cdr)
    elif msgtype == WRENCH_STAMPED:
        fast, batch = _wrench_decoder(topic, leg, cdr)
    elif msgtype == RANGE:
        fast, batch = _range_decoder(topic, sensor, cdr)
    elif msgtype == IMU:
        fast, batch = _imu_decoder(topic, cdr)
    elif msgtype in (TF_MESSAGE, TF1_MESSAGE):
        fast = _tf_decoder(topic, static, cdr)
    elif msgtype == ODOMETRY:
        fast = _odometry_decoder(topic, cdr)
    else:
        fast = _scan_decoder(topic, msgtype == MULTI_ECHO, cdr)
    return (_little_endian_or(fast, generic) if cdr else fast), batch, usage, resolved


class RosLogReader(LogReader):
    """The shared part of the ROS readers: connections -> topics, raw messages -> records.

    A subclass fills :attr:`connections`, the message count and times in its constructor, calls
    :meth:`_finish_open`, and implements :meth:`_raw` (log time, connection key, bytes) in
    log-time order.
    """

    ros_version: int = 2

    def __init__(self, path: Any, cfg: Config) -> None:
        super().__init__(path, cfg)
        self.connections: list[RosConnection] = []
        self._resolver: TypeResolver | None = None

    @abstractmethod
    def _raw(self) -> Iterator[tuple[int, int, bytes]]:
        """Yield (log time ns, connection key, serialised message) in log-time order."""

    def _raw_blocks(self) -> Iterator[Sequence[tuple[int, int, bytes]]]:
        """Yield the messages of :meth:`_raw`, in the same order, in lists."""
        raw = self._raw()
        while True:
            block = list(islice(raw, BLOCK_MESSAGES))
            if not block:
                return
            yield block

    def _resolver_for(self) -> TypeResolver:
        if self._resolver is None:
            self._resolver = TypeResolver(self.ros_version)
        return self._resolver

    def _finish_open(self, extra_topics: Sequence[tuple[str, str]] = ()) -> None:
        """Build :attr:`topics` from the connections (plus empty topics other metadata lists)."""
        by_topic: dict[str, list[RosConnection]] = {}
        for c in self.connections:
            by_topic.setdefault(c.topic, []).append(c)
        infos: list[TopicInfo] = []
        resolver = self._resolver_for()
        for topic, conns in by_topic.items():
            types = sorted({c.msgtype for c in conns})
            encodings = sorted({c.encoding for c in conns})
            uses, reasons, sources = [], [], []
            for c in conns:
                _dec, usage, resolved = make_decoder(c, self.cfg, resolver)
                uses.append(usage.text)
                if resolved is not None:
                    sources.append(resolved.source)
                    reasons.append(usage.reason)
                elif c.definition.strip():
                    sources.append("log")
                    reasons.append(usage.reason)
                elif c.msgtype in builtin_store(self.ros_version).fielddefs:
                    sources.append("built-in")
                    reasons.append(usage.reason)
                else:
                    sources.append("none")
                    reasons.append(f"{usage.reason}; no message definition in the log and not "
                                   "a standard type: cannot be decoded")
            use = next((u for u in uses if u), "")
            reason = "" if use else next((r for r in reasons if r), "")
            src = next((s for s in ("log", "built-in", "none") if s in sources), "")
            infos.append(TopicInfo(topic, "|".join(types), sum(c.count for c in conns),
                                   "|".join(encodings), len(conns), src, use, reason))
        known = set(by_topic)
        for topic, msgtype in extra_topics:
            if topic in known:
                continue
            known.add(topic)
            usage = classify(topic, msgtype, self.cfg)
            infos.append(TopicInfo(topic, msgtype, 0, "cdr", 0, "", usage.text, usage.reason))
        self.topics = sorted(infos, key=lambda ti: ti.name)

    def message_times(self) -> Iterator[tuple[str, int]]:
        """Return an iterator over (topic, log time ns) of every message, in log-time order."""
        topic_of = {c.key: c.topic for c in self.connections}
        for log_ns, key, _data in self._raw():
            yield topic_of.get(key, "?"), log_ns

    def _records(self) -> Iterator[Record]:
        for block in self._record_blocks():
            yield from block

    def _record_blocks(self) -> Iterator[list[Record]]:
        # The raw messages are taken a block at a time; in a block the messages of each
        # connection that has a BatchDecoder go through it together, the others (and the
        # messages it leaves) one by one. The records keep the message order.
        resolver = self._resolver_for()
        decoders: dict[int, Decoder] = {}
        batches: dict[int, BatchDecoder] = {}
        topic_of: dict[int, str] = {}
        for c in self.connections:
            dec, batch, _usage, _resolved = make_decoders(c, self.cfg, resolver)
            if dec is not None:
                decoders[c.key] = dec
                topic_of[c.key] = c.topic
                if batch is not None:
                    batches[c.key] = batch
        made: Counter[int] = Counter()  # messages that gave records, per connection
        skipped: dict[int, Counter[str]] = {k: Counter() for k in decoders}
        # per connection: (failures, index of the first on its connection, its log time, its
        # text, its index in the log)
        failures: dict[int, tuple[int, int, int, str, int]] = {}
        seen: Counter[int] = Counter()  # messages taken so far, per connection
        done = 0
        try:
            for msgs in self._raw_blocks():
                n = len(msgs)
                if n == 0:
                    continue
                if n < BATCH_MIN:  # too few to group: as one part per message
                    parts: Any = [[i] for i in range(n)]
                    keys: Any = [m[1] for m in msgs]
                else:
                    keys = np.fromiter((m[1] for m in msgs), dtype=np.int64, count=n)
                    order = np.argsort(keys, kind="stable")
                    parts = np.split(order, np.flatnonzero(np.diff(keys[order])) + 1)
                out: list[Any] = [None] * n
                for part in parts:
                    key = int(keys[part[0]])
                    dec = decoders.get(key)
                    if dec is None:
                        continue
                    where = list(part) if n < BATCH_MIN else part.tolist()
                    first = seen[key]
                    seen[key] += len(where)
                    batch = batches.get(key)
                    if batch is not None and len(where) >= BATCH_MIN:
                        got, taken = batch([msgs[i][2] for i in where],
                                           [msgs[i][0] for i in where])
                        made[key] += taken
                    else:
                        got, taken = [None] * len(where), 0
                    if taken == len(where):
                        for i, rec in zip(where, got, strict=True):
                            out[i] = rec
                        continue
                    for j, (i, rec) in enumerate(zip(where, got, strict=True)):
                        if rec is not None:
                            out[i] = rec
                            continue
                        log_ns, _key, data = msgs[i]
                        try:
                            res = dec(data, log_ns)
                        except Exception as exc:  # noqa: BLE001 - a bad message is a defect
                            res = "undecodable"
                            fail = failures.get(key)
                            failures[key] = (fail[0] + 1, *fail[1:]) if fail else (
                                1, first + j, log_ns, _one_line(exc), done + i)
                        if res.__class__ is str:
                            skipped[key][res] += 1  # type: ignore[index]
                            continue
                        made[key] += 1
                        out[i] = res
                done += n
                block: list[Record] = []
                append, extend = block.append, block.extend
                for res in out:
                    if res is None:
                        continue
                    if res.__class__ is tuple or res.__class__ is list:
                        extend(res)
                    else:
                        append(res)
                yield block
        finally:
            for key, topic in topic_of.items():
                if made[key] or skipped[key]:
                    usage = self.topic_usage(topic)
                    usage.records += made[key]
                    usage.skipped.update(skipped[key])
            for key, (count, i, log_ns, text, _at) in sorted(failures.items(),
                                                              key=lambda kv: kv[1][4]):
                self.note(f"{count} message(s) on {topic_of[key]} could not be decoded (first: "
                          f"message {i} at log time {log_ns} ns: {text})")


BLOCK_MESSAGES = 8192
"""Raw messages a ROS reader decodes together (see :class:`BatchDecoder`)."""


# ---------------------------------------------------------------- encoders (for the writers)

_HDR2_PACK = struct.Struct("<iII").pack
_HDR1_PACK = struct.Struct("<IIII").pack


def _cdr_pad(out: bytearray, align: int) -> None:
    # CDR aligns relative to the end of the 4-byte encapsulation header.
    out += b"\0" * ((4 - len(out)) & (align - 1))


def _stamp_parts(t_ns: int, cdr: bool = True) -> tuple[int, int]:
    """Return (sec, nsec) of a time; ValueError beyond ROS time (int32 / uint32 seconds)."""
    sec, nsec = divmod(int(t_ns), _NS)
    lo, hi = (-(2**31), 2**31 - 1) if cdr else (0, 2**32 - 1)
    if not lo <= sec <= hi:
        kind = "ROS 2 (int32 seconds)" if cdr else "ROS 1 (uint32 seconds)"
        raise ValueError(f"t_ns = {t_ns} is outside the time range of {kind}")
    return sec, nsec


def _cdr_begin(t_ns: int, frame: str) -> bytearray:
    sec, nsec = _stamp_parts(t_ns, True)
    fb = frame.encode()
    out = bytearray(b"\x00\x01\x00\x00")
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
            out += _U32.pack(len(b) + 1) + b + b"\0"
        else:
            out += _U32.pack(len(b)) + b
    return bytes(out)


def _f64_bytes(a: NDArray[np.float64]) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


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


# CDR encapsulation header: little-endian CDR, no options.
_ENCAP = b"\x00\x01\x00\x00"


def _enc_fixed(kind: str, t_ns: int, frame: str, values: Sequence[float], cdr: bool,
               head: tuple[int, ...] = ()) -> bytes:
    st, fb, _ = _fixed_layout(kind, frame, cdr)
    sec, nsec = _stamp_parts(t_ns, cdr)
    return st.pack(_ENCAP if cdr else 0, sec, nsec, len(fb), fb, *head, *values)


def _enc_joint_state(rec: JointState, cdr: bool) -> bytes:
    names = tuple(rec.names)
    pos = rec.position_rad.tolist()
    st, fb, block = _fixed_layout("joints", "", cdr, names, len(pos))
    sec, nsec = _stamp_parts(rec.t_ns, cdr)
    return st.pack(_ENCAP if cdr else 0, sec, nsec, len(fb), fb, len(names), block, len(pos),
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
        out += _U32.pack(len(b) + 1) + b + b"\0"
    else:
        out += _U32.pack(len(b)) + b


def _enc_tf(recs: Sequence[Transform], cdr: bool) -> bytes:
    out = bytearray(b"\x00\x01\x00\x00") if cdr else bytearray()
    out += _U32.pack(len(recs))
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
        out += _D3.pack(*(float(x) for x in rec.translation_m))
        out += _D4.pack(*(float(x) for x in rec.rotation_xyzw))
    return bytes(out)


def _enc_odometry(rec: Odometry, cdr: bool) -> bytes:
    out = _cdr_begin(rec.t_ns, rec.parent) if cdr else _ros1_begin(rec.t_ns, rec.parent)
    _enc_string(out, rec.child, cdr)
    if cdr:
        _cdr_pad(out, 8)
    out += _D3.pack(*(float(x) for x in rec.position_m))
    out += _D4.pack(*(float(x) for x in rec.orientation_xyzw))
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
    out += _U32.pack(n)
    out += np.ascontiguousarray(rec.ranges_m, dtype="<f4").tobytes()
    if cdr:
        _cdr_pad(out, 4)
    out += _U32.pack(0)  # no intensities
    return bytes(out)


def _enc_point_cloud(rec: PointCloud, cdr: bool) -> bytes:
    pts = np.ascontiguousarray(rec.points_m, dtype="<f4").reshape(-1, 3)
    n = pts.shape[0]
    out = _cdr_begin(rec.t_ns, rec.frame_id) if cdr else _ros1_begin(rec.t_ns, rec.frame_id)
    if cdr:
        _cdr_pad(out, 4)
    out += struct.pack("<II", 1, n)  # height, width
    out += _U32.pack(3)
    for i, name in enumerate("xyz"):
        _enc_string(out, name, cdr)
        if cdr:
            _cdr_pad(out, 4)
        out += struct.pack("<IBI", 4 * i, 7, 1) if not cdr else (
            _U32.pack(4 * i) + bytes((7,)) + b"\0\0\0" + _U32.pack(1))
    out.append(0)  # is_bigendian
    if cdr:
        _cdr_pad(out, 4)
    out += struct.pack("<II", 12, 12 * n)  # point_step, row_step
    out += _U32.pack(12 * n)
    out += pts.tobytes()
    out.append(1)  # is_dense
    return bytes(out)


class Outgoing(NamedTuple):
    """One message to write: topic, normalised type, log time and the serialised bytes."""

    topic: str
    msgtype: str
    t_ns: int
    data: bytes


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
        return (tp.laser if rec.sensor == "laser" else tp.ir), RANGE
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
