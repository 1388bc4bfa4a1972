"""Hand-written decoders of the high-rate and the slow-to-decode types, and batch decoding.

JointState, WrenchStamped, Range and Imu (the high-rate sensors), and TFMessage, Odometry,
LaserScan and MultiEchoLaserScan (whose generic decoding is slow: TF at body-pose rate,
odometry, scans with one object per beam) are read from little-endian CDR (ROS 2) and ROS 1
serialisation with ``struct.unpack_from`` at fixed offsets, when the log's definition of the
type is the standard one (:func:`fast_decoder`). The fixed-layout ones also decode many
messages at once (:class:`BatchDecoder`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    LaserScan,
    Odometry,
    Range,
    Record,
    Transform,
)
from aigtool.ingest.ros.classify import (
    ULTRASOUND_SKIP,
    TopicRole,
    bad_foot_frame,
    leg_from_frame,
    range_sensor,
)
from aigtool.ingest.ros.names import (
    IMU,
    JOINT_STATE,
    MULTI_ECHO,
    ODOMETRY,
    RANGE,
    TF_TYPES,
    WRENCH_STAMPED,
    norm_frame,
)
from aigtool.ingest.ros.wire import D3, NS, U32, DecodeError, Decoder
from aigtool.ingest.table import FootRows, ImuRows, JointRows, RangeRows, Rows

_HDR2 = struct.Struct("<iII")  # CDR std_msgs/Header: sec, nanosec, frame_id length incl. NUL
_HDR1 = struct.Struct("<IIII")  # ROS 1 std_msgs/Header: seq, sec, nsec, frame_id length
_F4 = struct.Struct("<4f")
_D37 = struct.Struct("<37d")  # Imu: orientation 4, cov 9, angular 3, cov 9, linear 3, cov 9
_D7 = struct.Struct("<7d")  # translation + rotation, position + orientation
_F7 = struct.Struct("<7f")  # LaserScan: angles, times, range limits
_STAMP2 = struct.Struct("<iI")
_STAMP1 = struct.Struct("<III")
_F32 = struct.Struct("<f")


def _cdr_header(buf: bytes) -> tuple[int, str, int]:
    """Return (stamp ns, frame id, offset after the header) of a little-endian CDR message."""
    sec, nsec, n = _HDR2.unpack_from(buf, 4)
    end = 16 + n
    if n == 0 or end > len(buf):
        raise DecodeError(f"frame_id length {n} does not fit in {len(buf)} bytes")
    return sec * NS + nsec, buf[16:end - 1].decode("utf-8", "replace"), end


def _ros1_header(buf: bytes) -> tuple[int, str, int]:
    """Return (stamp ns, frame id, offset after the header) of a ROS 1 message."""
    _seq, sec, nsec, n = _HDR1.unpack_from(buf, 0)
    end = 16 + n
    if end > len(buf):
        raise DecodeError(f"frame_id length {n} does not fit in {len(buf)} bytes")
    return sec * NS + nsec, buf[16:end].decode("utf-8", "replace"), end


def _header_then_doubles(buf: bytes, cdr: bool) -> tuple[int, str, int]:
    """Return a std_msgs/Header's stamp and frame id, and the position of the float64 fields
    that follow it (CDR aligns them to 8 bytes of the payload after its 4-byte header)."""
    if cdr:
        stamp, frame, pos = _cdr_header(buf)
        return stamp, frame, pos + ((4 - pos) & 7)
    return _ros1_header(buf)


def _cdr_string(buf: bytes, pos: int) -> tuple[str, int]:
    pos += (4 - pos) & 3
    (n,) = U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if n == 0 or end > len(buf):
        raise DecodeError(f"string length {n} at offset {pos} does not fit in {len(buf)} bytes")
    return buf[pos + 4:end - 1].decode("utf-8", "replace"), end


def _ros1_string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise DecodeError(f"string length {n} at offset {pos} does not fit in {len(buf)} bytes")
    return buf[pos + 4:end].decode("utf-8", "replace"), end


def _is_cdr_le(buf: bytes) -> bool:
    # Encapsulation header 00 01 = CDR little-endian; big-endian CDR goes the generic way.
    return len(buf) >= 4 and buf[0] == 0 and buf[1] == 1


def little_endian_or(fast: Decoder, generic: Decoder) -> Decoder:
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
        (n,) = U32.unpack_from(buf, pos)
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
                (ln,) = U32.unpack_from(buf, pos)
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
        (m,) = U32.unpack_from(buf, pos)
        pos += 4
        if cdr and m:
            pos += (4 - pos) & 7
        return stamp, names, pos, m

    return layout


def joint_state_decoder(topic: str, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    """Return the decoder and the batch decoder of a JointState topic (positions only)."""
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

    def make(t: NDArray[np.int64], values: NDArray[np.uint8], names: tuple[str, ...]) -> Rows:
        return JointRows(t, names, _readonly(values.view("<f8")[:, :len(names)]), topic)

    return decode, BatchDecoder(cdr, head, make)


def wrench_decoder(topic: str, leg: str | None, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    """Return the decoders of a WrenchStamped topic: the foot `leg`, else from the frame id."""
    def layout(buf: bytes) -> tuple[int, str, int]:
        return _header_then_doubles(buf, cdr)

    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        stamp, frame, pos = layout(buf)
        the_leg = leg if leg is not None else leg_from_frame(frame)
        if the_leg is None:
            return bad_foot_frame(frame)
        force = np.array(D3.unpack_from(buf, pos), dtype=np.float64)
        return (FootForce(stamp or log_ns, the_leg, force, topic),)

    def head(buf: bytes) -> tuple[Any, int, int] | None:
        _stamp, frame, pos = layout(buf)
        the_leg = leg if leg is not None else leg_from_frame(frame)
        return None if the_leg is None else (the_leg, pos, 24)

    def make(t: NDArray[np.int64], values: NDArray[np.uint8], the_leg: str) -> Rows:
        return FootRows(t, the_leg, _readonly(values.view("<f8")), topic)

    return decode, BatchDecoder(cdr, head, make)



def range_decoder(topic: str, sensor: str | None, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    """Return the decoders of a Range topic: sensor kind `sensor`, else by radiation_type."""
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
        kind = range_sensor(sensor, radiation)
        if kind is None:
            return ULTRASOUND_SKIP
        return (Range(stamp or log_ns, kind, norm_frame(frame), rng, rmin, rmax, fov, topic),)

    def head(buf: bytes) -> tuple[Any, int, int] | None:
        _stamp, frame, radiation, pos = layout(buf)
        kind = range_sensor(sensor, radiation)
        return None if kind is None else ((kind, norm_frame(frame)), pos, 16)

    def make(t: NDArray[np.int64], values: NDArray[np.uint8], info: tuple[str, str]) -> Rows:
        kind, frame = info
        return RangeRows(t, kind, frame, _readonly(values.view("<f4")), topic)

    return decode, BatchDecoder(cdr, head, make)


def imu_decoder(topic: str, cdr: bool) -> tuple[Decoder, BatchDecoder]:
    """Return the decoders of an Imu topic (no orientation where its covariance[0] is -1)."""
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

    def make(t: NDArray[np.int64], values: NDArray[np.uint8], frame: str) -> Rows:
        v = _readonly(values.view("<f8"))
        return ImuRows(t, frame, v[:, 13:16], v[:, 25:28], topic, v[:, 0:4], v[:, 4] == -1.0)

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
    array, kept as :class:`~aigtool.ingest.table.Rows` (one array per field), whose records
    hold read-only rows of it. The records equal those of the one-by-one decoder; a message
    the batch does not take (another layout, a skip, bytes that do not decode) is left for
    the one-by-one decoder.

    Parameters
    ----------
    cdr : bool
        Little-endian CDR (the 4-byte encapsulation header must agree too) or ROS 1.
    head : callable
        ``head(buf) -> (info, offset of the values, their size in bytes)``, or None when the
        message is not one the batch makes (a skip); may raise on bytes that do not decode.
    make : callable
        ``make(stamps, values, info) -> Rows``: `values` is the (n, size) uint8 matrix of
        the values, `stamps` the record times (int64: header stamp, else log time).
    """

    def __init__(self, cdr: bool,
                 head: Callable[[bytes], tuple[Any, int, int] | None],
                 make: Callable[[NDArray[np.int64], NDArray[np.uint8], Any], Rows]) -> None:
        self.cdr = cdr
        self.head = head
        self.make = make

    def __call__(self, raw: RawBatch, where: NDArray[np.int64]
                 ) -> tuple[NDArray[np.int64], list[Rows]]:
        """Return which of the messages at `where` of `raw` were taken, and their records.

        The taken ones are given by their indices into `where`, in the order of the records,
        which come as :class:`~aigtool.ingest.table.Rows`, one per layout. The values are read
        straight out of the batch's buffer (no bytes object per message).
        """
        taken: list[NDArray[np.int64]] = []
        out: list[Rows] = []
        sizes = raw.length[where]
        for size in sorted(set(sizes.tolist())):  # np.unique would import numpy.ma
            idx = np.flatnonzero(sizes == size)
            if len(idx) < BATCH_MIN:
                continue
            first = raw.data(int(where[idx[0]]))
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
            rows = raw.rows(where[idx], size)
            head12 = np.ascontiguousarray(rows[:, :12]).view("<u4")  # (n, 3)
            same = _same_bytes(rows, 12, at)
            if self.cdr:
                same &= head12[:, 0] == head12[0, 0]
            if not same.all():
                idx, rows, head12 = idx[same], rows[same], head12[same]
            sec = head12[:, 1].view("<i4") if self.cdr else head12[:, 1]
            t = sec.astype(np.int64) * NS + head12[:, 2].astype(np.int64)
            if not t.all():  # no header stamp: the log time
                t = np.where(t != 0, t, raw.log_ns[where[idx]])
            out.append(self.make(t, np.ascontiguousarray(rows[:, at:at + n_bytes]), info))
            taken.append(idx)
        if not taken:
            return np.zeros(0, dtype=np.int64), out
        return (taken[0] if len(taken) == 1 else np.concatenate(taken)), out


def _same_bytes(rows: NDArray[np.uint8], lo: int, hi: int) -> NDArray[np.bool_]:
    """Return which rows have the first row's bytes in columns [lo, hi) (compared 8 at a time)."""
    w = (hi - lo) // 8 * 8
    same = np.ones(len(rows), dtype=np.bool_)
    if w:
        words = np.ascontiguousarray(rows[:, lo:lo + w]).view("<u8")
        same = (words == words[0]).all(axis=1)
    if lo + w < hi:
        same &= (rows[:, lo + w:hi] == rows[0, lo + w:hi]).all(axis=1)
    return same


def tf_decoder(topic: str, static: bool, cdr: bool) -> Decoder:
    """Return the decoder of a TFMessage topic: one Transform per entry."""
    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        pos = 4 if cdr else 0  # after the CDR encapsulation header
        (n,) = U32.unpack_from(buf, pos)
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
            out.append(Transform(sec * NS + nsec or log_ns, norm_frame(parent),
                                 norm_frame(child), np.array(v[0:3], dtype=np.float64),
                                 np.array(v[3:7], dtype=np.float64), static, topic))
        return out if out else "TFMessage without transforms"

    return decode


def odometry_decoder(topic: str, cdr: bool) -> Decoder:
    """Return the decoder of an Odometry topic (the pose only)."""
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


def scan_decoder(topic: str, multi_echo: bool, cdr: bool, last_echo: bool = False) -> Decoder:
    """Return the decoder of a LaserScan topic, or of a MultiEchoLaserScan (first or last echo)."""
    def decode(buf: bytes, log_ns: int) -> Sequence[Record] | str:
        if cdr:
            stamp, frame, pos = _cdr_header(buf)
            pos += (4 - pos) & 3
        else:
            stamp, frame, pos = _ros1_header(buf)
        amin, _amax, ainc, _tinc, _scan_time, rmin, rmax = _F7.unpack_from(buf, pos)
        pos += 28
        (n,) = U32.unpack_from(buf, pos)
        pos += 4
        if not multi_echo:
            if pos + 4 * n > len(buf):
                raise DecodeError(f"{n} ranges at offset {pos} overrun {len(buf)} bytes")
            ranges = np.frombuffer(buf, "<f4", n, pos).astype(np.float64)
        else:
            first = [math.nan] * n
            unpack_u32, unpack_f32 = U32.unpack_from, _F32.unpack_from
            for i in range(n):
                if cdr:
                    pos += (4 - pos) & 3
                (c,) = unpack_u32(buf, pos)
                if c:
                    first[i] = unpack_f32(buf, pos + 4 * (c if last_echo else 1))[0]
                pos += 4 + 4 * c
            if pos > len(buf):
                raise DecodeError(f"echoes overrun the message ({pos} of {len(buf)} bytes)")
            ranges = np.array(first, dtype=np.float64)
        return (LaserScan(stamp or log_ns, norm_frame(frame), amin, ainc, rmin, rmax, ranges,
                          topic),)

    return decode


def fast_decoder(msgtype: str, topic: str, role: TopicRole, cdr: bool
                 ) -> tuple[Decoder, BatchDecoder | None]:
    """Return the hand-written decoder of a type (one of FAST_TYPES), and its batch decoder.

    The batch decoder is None unless the type has a fixed layout (JointState, WrenchStamped,
    Range, Imu). The decoder reads little-endian CDR (`cdr`) or ROS 1 serialisation.
    """
    if msgtype == JOINT_STATE:
        return joint_state_decoder(topic, cdr)
    if msgtype == WRENCH_STAMPED:
        return wrench_decoder(topic, role.leg, cdr)
    if msgtype == RANGE:
        return range_decoder(topic, role.sensor, cdr)
    if msgtype == IMU:
        return imu_decoder(topic, cdr)
    if msgtype in TF_TYPES:
        return tf_decoder(topic, role.static, cdr), None
    if msgtype == ODOMETRY:
        return odometry_decoder(topic, cdr), None
    return scan_decoder(topic, msgtype == MULTI_ECHO, cdr, role.last_echo), None
