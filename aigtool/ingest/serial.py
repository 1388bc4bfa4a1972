"""LAURON serial protocol v1: frame codec, streaming decoder and format sniffing.

The wire format is specified in docs/serial-protocol.md; this module is its reference
implementation. In short, every frame is::

    A5 4C | version u8 | type u8 | length u16 | t_ns i64 | header CRC u16 | payload | frame CRC u16

little-endian, CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0) over the
header bytes 0-13 and over every frame byte before the frame CRC. Robot-to-host frames carry the
joint encoders, the foot forces, the laser and IR ranges (stamped with the head angles) and the
IMU; the host-to-robot direction carries scan requests.

Decoding is split in two parts that both :func:`decode_bytes` and :class:`StreamDecoder` share,
so that any chunking of a stream gives the same records and counts: a sequential framing walk
(``bytes.find`` for the sync, ``binascii.crc_hqx`` for the CRCs, C speed per frame) that only
decides once all bytes of a candidate frame are present, and a vectorised numpy pass that turns
the accepted frames of one type into records at once.
"""

from __future__ import annotations

import binascii
import gc
import math
import operator
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from aigtool.config import LEG_NAMES
from aigtool.errors import IngestError
from aigtool.ingest.records import FootForce, Imu, JointState, Range, Record, ScanRequest

__all__ = [
    "ACCEL_LSB_MPS2", "DEFAULT_BAUD", "FORCE_LSB_N", "FRAME_CRC_SIZE", "FRAME_OVERHEAD",
    "FRAME_SOURCES", "GYRO_LSB_RPS", "HEADER_SIZE", "HEAD_JOINT_NAMES", "JOINT_LSB_RAD",
    "JOINT_NAMES", "MAX_PAYLOAD", "PAYLOAD_SIZES", "POSITION_LSB_M", "PROTOCOL_VERSION", "SYNC",
    "DecodeStats", "FootFrame", "Frame", "FrameType", "ImuFrame", "JointFrame", "RangeFrame",
    "ScanRequestFrame", "StreamDecoder", "crc16", "decode_bytes", "encode_frame",
    "encode_raw_frame", "encode_records", "frame_records", "frame_type_of",
    "looks_like_serial", "quantize_records",
]

# ---------------------------------------------------------------- constants of the wire format

SYNC = b"\xa5\x4c"
"""The two sync bytes that open every frame (0xA5, then ASCII 'L' for LAURON)."""

PROTOCOL_VERSION = 1
HEADER_SIZE = 16
"""Sync (2) + version (1) + type (1) + length (2) + t_ns (8) + header CRC (2)."""
FRAME_CRC_SIZE = 2
FRAME_OVERHEAD = HEADER_SIZE + FRAME_CRC_SIZE
MAX_PAYLOAD = 1024
"""Longest payload of any frame of any version; a longer length field is a length error."""
DEFAULT_BAUD = 460800
"""Line rate the protocol budget is made for (8N1; see docs/serial-protocol.md)."""

JOINT_LSB_RAD = 1e-6
FORCE_LSB_N = 1e-3
GYRO_LSB_RPS = 1e-6
ACCEL_LSB_MPS2 = 1e-5
POSITION_LSB_M = 1e-4

JOINT_NAMES: tuple[str, ...] = tuple(
    f"{leg}_{joint}" for leg in LEG_NAMES for joint in ("coxa", "femur", "tibia")
) + ("head_pan", "head_tilt")
"""The 20 joints of an encoder frame, in wire order: legs LF..RR x coxa, femur, tibia; head."""

HEAD_JOINT_NAMES: tuple[str, ...] = ("head_pan", "head_tilt")

_CRC_INIT = 0xFFFF
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_UINT32_MAX = 2**32 - 1
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_F32_MAX = float(np.finfo(np.float32).max)


class FrameType(IntEnum):
    """Frame type byte of protocol v1; types >= 0x80 travel host-to-robot."""

    ENCODERS = 0x01
    FEET = 0x02
    LASER = 0x03
    IR = 0x04
    IMU = 0x05
    SCAN_REQUEST = 0x81


PAYLOAD_SIZES: dict[FrameType, int] = {
    FrameType.ENCODERS: 20 * 4,
    FrameType.FEET: 18 * 4,
    FrameType.LASER: 24,
    FrameType.IR: 24,
    FrameType.IMU: 24,
    FrameType.SCAN_REQUEST: 12,
}
"""Exact payload length of every v1 frame type, in bytes."""

FRAME_SOURCES: dict[FrameType, str] = {
    FrameType.ENCODERS: "encoders",
    FrameType.FEET: "feet",
    FrameType.LASER: "laser",
    FrameType.IR: "ir",
    FrameType.IMU: "imu",
    FrameType.SCAN_REQUEST: "scan_request",
}
"""The `source` of the records decoded from each frame type."""

_RANGE_TYPES = {"laser": FrameType.LASER, "ir": FrameType.IR}
_RANGE_FRAME_IDS = {"laser": "laser_link", "ir": "ir_link"}
_IMU_FRAME_ID = "imu_link"

# Header after the sync: version, type, length, t_ns, header CRC.
_HDR = struct.Struct("<BBHqH")
_U16 = struct.Struct("<H")
_I64 = struct.Struct("<q")
_SYNC_HDR = struct.Struct("<2sBBHq")
_JOINT_PAYLOAD = struct.Struct("<20i")
_FOOT_PAYLOAD = struct.Struct("<18i")
_IMU_PAYLOAD = struct.Struct("<6i")
_RANGE_PAYLOAD = struct.Struct("<ii4f")
_SCAN_PAYLOAD = struct.Struct("<iiI")

# Per type byte (v1): expected payload length, -1 for a type v1 does not know.
_EXPECTED_LEN = [-1] * 256
for _ft, _n in PAYLOAD_SIZES.items():
    _EXPECTED_LEN[_ft] = _n

# Records each v1 frame type decodes to, indexed by type byte.
_RECORDS_PER_FRAME = np.zeros(256, dtype=np.int64)
for _ft, _n in {FrameType.ENCODERS: 1, FrameType.FEET: 6, FrameType.LASER: 2, FrameType.IR: 2,
                FrameType.IMU: 1, FrameType.SCAN_REQUEST: 1}.items():
    _RECORDS_PER_FRAME[_ft] = _n

_RANGE_DTYPE = np.dtype([("pan", "<i4"), ("tilt", "<i4"), ("range", "<f4"), ("min", "<f4"),
                         ("max", "<f4"), ("fov", "<f4")])
_SCAN_DTYPE = np.dtype([("x", "<i4"), ("y", "<i4"), ("size", "<u4")])


def crc16(data: bytes | bytearray | memoryview, crc: int = _CRC_INIT) -> int:
    """Return the CRC-16/CCITT-FALSE of `data` (poly 0x1021, init 0xFFFF, no reflection).

    Parameters
    ----------
    data : bytes-like
        The bytes to check.
    crc : int
        Running CRC to continue from; the default starts a new CRC.

    Returns
    -------
    int
        The 16-bit CRC; ``crc16(b"123456789") == 0x29B1``.
    """
    # binascii.crc_hqx is the same polynomial, unreflected, in C; its init value is a parameter.
    return binascii.crc_hqx(data, crc)


# ---------------------------------------------------------------- typed frames


@dataclass(frozen=True)
class JointFrame:
    """Joint encoder frame: the 20 angles of :data:`JOINT_NAMES`, radians, shape (20,)."""

    t_ns: int
    position_rad: ArrayLike


@dataclass(frozen=True)
class FootFrame:
    """Foot force frame: rows LF..RR (LEG_NAMES), columns x, y, z of the foot sensor frame, N."""

    t_ns: int
    force_n: ArrayLike  # shape (6, 3)


@dataclass(frozen=True)
class RangeFrame:
    """Laser or IR range frame, stamped with the head angles the reading was taken at."""

    t_ns: int
    sensor: str  # "laser" or "ir"
    pan_rad: float
    tilt_rad: float
    range_m: float
    min_range_m: float
    max_range_m: float
    field_of_view_rad: float = 0.0


@dataclass(frozen=True)
class ImuFrame:
    """Inertial box frame in imu_link: angular velocity (3,) rad/s, acceleration (3,) m/s^2."""

    t_ns: int
    angular_velocity_rps: ArrayLike
    linear_acceleration_mps2: ArrayLike


@dataclass(frozen=True)
class ScanRequestFrame:
    """Host-to-robot scan request: the square of side `size_m` around `center_xy_m` in odom."""

    t_ns: int
    center_xy_m: ArrayLike  # shape (2,)
    size_m: float


Frame = JointFrame | FootFrame | RangeFrame | ImuFrame | ScanRequestFrame


# ---------------------------------------------------------------- encoding


def _where(kind: str, t_ns: object) -> str:
    return f"{kind} frame at t_ns={t_ns}"


def _check_t_ns(t_ns: object, kind: str) -> int:
    """Return `t_ns` as a Python int, refusing non-integers and values outside int64."""
    try:
        value = operator.index(t_ns)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{_where(kind, t_ns)}: t_ns must be an integer, got "
                         f"{type(t_ns).__name__}") from None
    if not _INT64_MIN <= value <= _INT64_MAX:
        raise ValueError(f"{_where(kind, t_ns)}: t_ns = {value} does not fit in int64")
    return value


def _floats(values: ArrayLike, shape: tuple[int, ...], what: str, kind: str,
            t_ns: object) -> list[float]:
    """Return array-like `values` of the given shape as a flat list of floats."""
    a = values if type(values) is np.ndarray else np.asarray(values, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{_where(kind, t_ns)}: {what} must have shape {shape}, got {a.shape}")
    return a.ravel().tolist()  # type: ignore[no-any-return]


def _counts(flat: list[float], lsb: float, what: str, kind: str, t_ns: object,
            unsigned: bool = False) -> list[int]:
    """Return `flat` as integer counts of `lsb` (round half to even), checked for (u)int32.

    Plain Python: for the 1-20 values of one frame this is several times faster than numpy
    calls, and ``round`` rounds exactly like ``numpy.rint`` (half to even, same float64 quotient).
    """
    try:
        counts = [round(v / lsb) for v in flat]
    except (ValueError, OverflowError, TypeError):
        raise ValueError(f"{_where(kind, t_ns)}: {what} must be finite numbers, got "
                         f"{flat}") from None
    lo, hi = (0, _UINT32_MAX) if unsigned else (_INT32_MIN, _INT32_MAX)
    if min(counts) < lo or max(counts) > hi:
        raise ValueError(f"{_where(kind, t_ns)}: {what} = {flat} is outside the wire range "
                         f"[{lo * lsb:g}, {hi * lsb:g}]")
    return counts


def _f32(value: float, what: str, kind: str, t_ns: object) -> float:
    """Return `value` ready for a float32 field: NaN made canonical, overflow refused."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{_where(kind, t_ns)}: {what} must be a number, got {value!r}") from None
    if x != x:
        # One NaN bit pattern (0x7FC00000) keeps encode(decode(encode(x))) byte-identical.
        return math.nan
    if abs(x) > _F32_MAX and not math.isinf(x):
        raise ValueError(f"{_where(kind, t_ns)}: {what} = {x!r} does not fit in float32")
    return x


def _frame_bytes(frame_type: int, t_ns: int, payload: bytes,
                 version: int = PROTOCOL_VERSION) -> bytes:
    """Return sync, header, header CRC, payload and frame CRC (arguments already checked)."""
    head = _SYNC_HDR.pack(SYNC, version, frame_type, len(payload), t_ns)
    body = head + _U16.pack(binascii.crc_hqx(head, _CRC_INIT)) + payload
    return body + _U16.pack(binascii.crc_hqx(body, _CRC_INIT))


def _joint_frame(t_ns: object, flat: list[float]) -> bytes:
    counts = _counts(flat, JOINT_LSB_RAD, "position_rad", "encoder", t_ns)
    return _frame_bytes(FrameType.ENCODERS, _check_t_ns(t_ns, "encoder"),
                        _JOINT_PAYLOAD.pack(*counts))


def _foot_frame(t_ns: object, flat: list[float]) -> bytes:
    counts = _counts(flat, FORCE_LSB_N, "force_n", "foot", t_ns)
    return _frame_bytes(FrameType.FEET, _check_t_ns(t_ns, "foot"), _FOOT_PAYLOAD.pack(*counts))


def _range_frame(t_ns: object, sensor: str, pan_rad: float, tilt_rad: float, range_m: float,
                 min_range_m: float, max_range_m: float, field_of_view_rad: float) -> bytes:
    ftype = _RANGE_TYPES.get(sensor)
    if ftype is None:
        raise ValueError(f"{_where('range', t_ns)}: sensor must be 'laser' or 'ir', got "
                         f"{sensor!r}")
    pan, tilt = _counts([pan_rad, tilt_rad], JOINT_LSB_RAD, "head angles", sensor, t_ns)
    payload = _RANGE_PAYLOAD.pack(
        pan, tilt, _f32(range_m, "range_m", sensor, t_ns),
        _f32(min_range_m, "min_range_m", sensor, t_ns),
        _f32(max_range_m, "max_range_m", sensor, t_ns),
        _f32(field_of_view_rad, "field_of_view_rad", sensor, t_ns))
    return _frame_bytes(ftype, _check_t_ns(t_ns, sensor), payload)


def _imu_frame(t_ns: object, angular_velocity_rps: ArrayLike,
               linear_acceleration_mps2: ArrayLike) -> bytes:
    gyro = _counts(_floats(angular_velocity_rps, (3,), "angular_velocity_rps", "IMU", t_ns),
                   GYRO_LSB_RPS, "angular_velocity_rps", "IMU", t_ns)
    acc = _counts(_floats(linear_acceleration_mps2, (3,), "linear_acceleration_mps2", "IMU",
                          t_ns), ACCEL_LSB_MPS2, "linear_acceleration_mps2", "IMU", t_ns)
    return _frame_bytes(FrameType.IMU, _check_t_ns(t_ns, "IMU"), _IMU_PAYLOAD.pack(*gyro, *acc))


def _scan_frame(t_ns: object, center_xy_m: ArrayLike, size_m: float) -> bytes:
    kind = "scan request"
    x, y = _counts(_floats(center_xy_m, (2,), "center_xy_m", kind, t_ns), POSITION_LSB_M,
                   "center_xy_m", kind, t_ns)
    (size,) = _counts([size_m], POSITION_LSB_M, "size_m", kind, t_ns, unsigned=True)
    return _frame_bytes(FrameType.SCAN_REQUEST, _check_t_ns(t_ns, kind),
                        _SCAN_PAYLOAD.pack(x, y, size))


def encode_raw_frame(frame_type: int, t_ns: int, payload: bytes,
                     version: int = PROTOCOL_VERSION) -> bytes:
    """Return one complete frame with the given type byte, timestamp and payload.

    This is the framing layer alone: it does not check that the payload suits the type, so it
    also builds frames of unknown types or of other versions (for tests and for new types).

    Parameters
    ----------
    frame_type : int
        Type byte, 0-255.
    t_ns : int
        Robot timestamp, int64 nanoseconds.
    payload : bytes
        At most :data:`MAX_PAYLOAD` bytes.
    version : int
        Version byte, 0-255.

    Returns
    -------
    bytes
        ``len(payload) + FRAME_OVERHEAD`` bytes.
    """
    t = _check_t_ns(t_ns, f"type {frame_type!r}")
    if not (0 <= frame_type <= 255 and 0 <= version <= 255):
        raise ValueError(f"encode_raw_frame: frame type {frame_type} and version {version} must "
                         "be bytes (0-255)")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"encode_raw_frame: payload of {len(payload)} bytes exceeds "
                         f"MAX_PAYLOAD={MAX_PAYLOAD}")
    return _frame_bytes(frame_type, t, bytes(payload), version)


def encode_frame(frame: Frame) -> bytes:
    """Return the wire bytes of one typed frame.

    Fixed-point fields are rounded to the nearest count of their LSB (half to even); float32
    fields are rounded to nearest, NaN is sent as 0x7FC00000.

    Raises
    ------
    ValueError
        A value is not finite where it must be, is out of its wire range or has the wrong shape,
        or `frame` is not a frame type of this module.
    """
    if isinstance(frame, JointFrame):
        return _joint_frame(frame.t_ns, _floats(frame.position_rad, (20,), "position_rad",
                                                "encoder", frame.t_ns))
    if isinstance(frame, FootFrame):
        return _foot_frame(frame.t_ns, _floats(frame.force_n, (6, 3), "force_n", "foot",
                                               frame.t_ns))
    if isinstance(frame, RangeFrame):
        return _range_frame(frame.t_ns, frame.sensor, frame.pan_rad, frame.tilt_rad,
                            frame.range_m, frame.min_range_m, frame.max_range_m,
                            frame.field_of_view_rad)
    if isinstance(frame, ImuFrame):
        return _imu_frame(frame.t_ns, frame.angular_velocity_rps, frame.linear_acceleration_mps2)
    if isinstance(frame, ScanRequestFrame):
        return _scan_frame(frame.t_ns, frame.center_xy_m, frame.size_m)
    raise ValueError(f"encode_frame: cannot encode a {type(frame).__name__}; expected one of "
                     "JointFrame, FootFrame, RangeFrame, ImuFrame, ScanRequestFrame")


def _range_record_frame(rec: Range, pan_rad: float, tilt_rad: float, index: int) -> bytes:
    if rec.sensor not in _RANGE_TYPES:
        raise ValueError(f"encode_records: record {index} is a Range of sensor {rec.sensor!r}; "
                         "the serial line carries only 'laser' and 'ir'")
    if rec.frame_id != _RANGE_FRAME_IDS[rec.sensor]:
        raise ValueError(f"encode_records: record {index} ({rec.sensor} Range) has frame_id "
                         f"{rec.frame_id!r}, expected {_RANGE_FRAME_IDS[rec.sensor]!r}")
    return _range_frame(rec.t_ns, rec.sensor, pan_rad, tilt_rad, rec.range_m, rec.min_range_m,
                        rec.max_range_m, rec.field_of_view_rad)


def encode_records(records: Iterable[Record]) -> bytes:
    """Return the wire bytes that carry `records`, one frame per group, in order.

    A JointState of the 20 :data:`JOINT_NAMES` gives an encoder frame; six consecutive
    FootForce of one t_ns in LEG_NAMES order give one foot frame; a laser or IR Range gives a
    range frame, whose head angles are those of a JointState of :data:`HEAD_JOINT_NAMES` with the
    same t_ns directly before it (what :func:`decode_bytes` yields) or else those of the most
    recent 20-joint JointState; an Imu (without orientation) gives an IMU frame; a ScanRequest a
    scan request frame. The `source` fields are not sent: decoding sets :data:`FRAME_SOURCES`.

    Raises
    ------
    ValueError
        A record the serial line cannot carry (its type and index are named), records that do
        not group as above, or a value :func:`encode_frame` refuses.
    """
    recs = records if isinstance(records, Sequence) else list(records)
    out: list[bytes] = []
    head: tuple[float, float] | None = None
    i, n = 0, len(recs)
    while i < n:
        rec = recs[i]
        if isinstance(rec, JointState):
            names = tuple(rec.names)
            if names == JOINT_NAMES:
                flat = _floats(rec.position_rad, (20,), "position_rad", "encoder", rec.t_ns)
                out.append(_joint_frame(rec.t_ns, flat))
                head = (flat[18], flat[19])
                i += 1
                continue
            if names == HEAD_JOINT_NAMES:
                nxt = recs[i + 1] if i + 1 < n else None
                if not isinstance(nxt, Range) or nxt.t_ns != rec.t_ns:
                    raise ValueError(f"encode_records: record {i} is a head-only JointState that "
                                     "is not followed by the Range of the same t_ns it stamps")
                pan, tilt = _floats(rec.position_rad, (2,), "head angles", "range", rec.t_ns)
                out.append(_range_record_frame(nxt, pan, tilt, i + 1))
                i += 2
                continue
            raise ValueError(f"encode_records: record {i} is a JointState of joints "
                             f"{rec.names}; the serial line carries the 20 JOINT_NAMES, or the "
                             "two head joints right before a Range")
        if isinstance(rec, FootForce):
            group = recs[i:i + 6]
            forces: list[float] = []
            for leg, g in zip(LEG_NAMES, group, strict=False):
                if not isinstance(g, FootForce) or g.leg != leg or g.t_ns != rec.t_ns:
                    break
                forces += _floats(g.force_n, (3,), f"force_n of {leg}", "foot", rec.t_ns)
            if len(forces) != 18:
                got = [(type(g).__name__, getattr(g, "leg", None), getattr(g, "t_ns", None))
                       for g in group]
                raise ValueError(f"encode_records: records {i}.. must be six FootForce of "
                                 f"t_ns={rec.t_ns} in leg order {LEG_NAMES}, got {got}")
            out.append(_foot_frame(rec.t_ns, forces))
            i += 6
            continue
        if isinstance(rec, Range):
            if head is None:
                raise ValueError(f"encode_records: record {i} ({rec.sensor} Range at "
                                 f"t_ns={rec.t_ns}) has no head angles: no 20-joint JointState "
                                 "came before it")
            out.append(_range_record_frame(rec, head[0], head[1], i))
            i += 1
            continue
        if isinstance(rec, Imu):
            if rec.orientation_xyzw is not None:
                raise ValueError(f"encode_records: record {i} (Imu) has an orientation; "
                                 "LAURON's inertial box sends none")
            if rec.frame_id != _IMU_FRAME_ID:
                raise ValueError(f"encode_records: record {i} (Imu) has frame_id "
                                 f"{rec.frame_id!r}, expected {_IMU_FRAME_ID!r}")
            out.append(_imu_frame(rec.t_ns, rec.angular_velocity_rps,
                                  rec.linear_acceleration_mps2))
            i += 1
            continue
        if isinstance(rec, ScanRequest):
            out.append(_scan_frame(rec.t_ns, rec.center_xy_m, rec.size_m))
            i += 1
            continue
        raise ValueError(f"encode_records: record {i} is a {type(rec).__name__}, which the "
                         "serial protocol does not carry")
    return b"".join(out)


_SOURCE_TYPES = {source: int(ftype) for ftype, source in FRAME_SOURCES.items()}


def frame_type_of(rec: Record) -> int | None:
    """Return the type of the frame a decoded record came from, for the one record that stands
    for its frame (the LF force of a foot frame, the 20-joint JointState of an encoder frame,
    the Range of a laser or IR frame, ...); None for the others and for records of no frame.
    """
    if isinstance(rec, FootForce) and rec.leg != LEG_NAMES[0]:
        return None
    if isinstance(rec, JointState) and rec.source != FRAME_SOURCES[FrameType.ENCODERS]:
        return None  # the head JointState of a range frame
    return _SOURCE_TYPES.get(getattr(rec, "source", ""))


def frame_records(frame: Frame) -> list[Record]:
    """Return the records a typed frame stands for, with the wire's quantisation applied.

    The same records :func:`decode_bytes` yields for ``encode_frame(frame)``.
    """
    records, _ = decode_bytes(encode_frame(frame), "frame_records")
    return records


def quantize_records(records: Iterable[Record]) -> list[Record]:
    """Return `records` as they come out of the serial line: encoded, then decoded.

    A range reading comes back as the head JointState it was stamped with, then the Range.
    """
    out, _ = decode_bytes(encode_records(records), "quantize_records")
    return out


# ---------------------------------------------------------------- decoding


@dataclass
class DecodeStats:
    """What a decoder saw: counts of frames and of everything it skipped.

    After :meth:`StreamDecoder.close`, every byte fed is in a decoded frame, in an unknown
    frame, or counted in `bytes_skipped`.
    """

    bytes_total: int = 0
    """Bytes fed to the decoder."""
    frames_decoded: int = 0
    """Valid frames of a v1 type, turned into records."""
    bytes_skipped: int = 0
    """Bytes outside any valid frame: garbage, damaged frames, a truncated tail."""
    crc_failures: int = 0
    """Frames whose header was valid but whose frame CRC was not."""
    header_crc_failures: int = 0
    """Sync bytes followed by a header with a bad header CRC (damaged header or false sync)."""
    unknown_frames: int = 0
    """Valid frames of a type or protocol version this decoder does not know (skipped whole)."""
    length_errors: int = 0
    """Valid headers whose length is wrong for their v1 type or exceeds MAX_PAYLOAD."""
    truncated_frames: int = 0
    """Frames cut off by the end of the data (counted at close)."""

    @property
    def crc_errors(self) -> int:
        """Return all CRC rejections: frame CRC failures plus header CRC failures."""
        return self.crc_failures + self.header_crc_failures


def _walk(data: bytes, p: int, final: bool, st: DecodeStats,
          positions: list[int], types: list[int]) -> tuple[int, int]:
    """Frame `data` from offset `p`: append accepted v1 frames, count the rest.

    Returns ``(stop, need)``: the offset of the first byte not yet decided, and the length
    `data` must reach before a walk from `stop` can decide more (0 once `final`). A decision on
    a candidate frame is only taken when all its bytes are present, which makes the result
    independent of how the stream was chunked.
    """
    n = len(data)
    find = data.find
    hdr = _HDR.unpack_from
    u16 = _U16.unpack_from
    crc = binascii.crc_hqx
    init = _CRC_INIT
    expected = _EXPECTED_LEN
    add_pos = positions.append
    add_type = types.append
    skipped = decoded = 0
    need = 0
    while True:
        q = find(SYNC, p)
        if q < 0:
            # A last 0xA5 may be the first half of a sync whose second byte has not arrived.
            keep = 1 if (not final and n > p and data[n - 1] == 0xA5) else 0
            skipped += n - keep - p
            p = n - keep
            need = 0 if final else n + 1
            break
        skipped += q - p
        p = q
        if p + HEADER_SIZE > n:
            if not final:
                need = p + HEADER_SIZE
                break
            st.truncated_frames += 1
            skipped += 1
            p += 1
            continue
        version, ftype, length, _t_ns, hcrc = hdr(data, p + 2)
        if crc(data[p:p + HEADER_SIZE - 2], init) != hcrc:
            st.header_crc_failures += 1
            skipped += 1
            p += 1
            continue
        exp = expected[ftype] if version == PROTOCOL_VERSION else -1
        if (exp >= 0 and length != exp) or length > MAX_PAYLOAD:
            st.length_errors += 1
            skipped += 1
            p += 1
            continue
        end = p + FRAME_OVERHEAD + length
        if end > n:
            if not final:
                need = end
                break
            st.truncated_frames += 1
            skipped += 1
            p += 1
            continue
        if crc(data[p:end - 2], init) != u16(data, end - 2)[0]:
            st.crc_failures += 1
            skipped += 1
            p += 1
            continue
        if exp >= 0:
            add_pos(p)
            add_type(ftype)
            decoded += 1
        else:
            st.unknown_frames += 1
        p = end
    st.bytes_skipped += skipped
    st.frames_decoded += decoded
    return p, need


def _readonly(a: NDArray[Any]) -> NDArray[np.float64]:
    """Return the float64 array `a` made read-only (the values records share)."""
    a.flags.writeable = False
    return a


def _build(data: bytes, positions: list[int], types: list[int]) -> list[Record]:
    """Return the records of the accepted frames at `positions`, in stream order.

    All frames of one type are decoded at once: their payloads are gathered into an (n, L)
    byte matrix and reinterpreted with numpy; each record then holds a read-only row view.
    """
    if not positions:
        return []
    # Hundreds of thousands of new objects that all stay alive: the cyclic garbage collector
    # would rescan them again and again (half the decode time), and none of them forms a cycle.
    if len(positions) <= _FEW_FRAMES:
        return _build_few(data, positions, types)
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _build_records(data, positions, types)
    finally:
        if gc_was_enabled:
            gc.enable()


_FEW_FRAMES = 24
"""Up to this many frames per chunk (a live stream) are decoded one by one: the per-type
gathering of :func:`_build_records` costs more than it saves on a handful of frames."""


def _counts_i4(data: bytes, offset: int, n: int) -> NDArray[np.int32]:
    return np.frombuffer(data, dtype="<i4", count=n, offset=offset)


def _build_few(data: bytes, positions: list[int], types: list[int]) -> list[Record]:
    """Return the same records as :func:`_build_records`, decoding frame by frame."""
    out: list[Record] = []
    for p, ftype in zip(positions, types, strict=True):
        t = _I64.unpack_from(data, p + 6)[0]
        q = p + HEADER_SIZE
        source = FRAME_SOURCES[FrameType(ftype)]
        if ftype == FrameType.ENCODERS:
            out.append(JointState(t, JOINT_NAMES, _readonly(_counts_i4(data, q, 20)
                                                            * JOINT_LSB_RAD), source))
        elif ftype == FrameType.FEET:
            force = _readonly(_counts_i4(data, q, 18).reshape(6, 3) * FORCE_LSB_N)
            for j, leg in enumerate(LEG_NAMES):
                out.append(FootForce(t, leg, force[j], source))
        elif ftype in (FrameType.LASER, FrameType.IR):
            pan, tilt, r, lo, hi, fov = _RANGE_PAYLOAD.unpack_from(data, q)
            angles = _readonly(np.array([pan, tilt], dtype=np.int32) * JOINT_LSB_RAD)
            out.append(JointState(t, HEAD_JOINT_NAMES, angles, source))
            out.append(Range(t, source, _RANGE_FRAME_IDS[source], r, lo, hi, fov, source))
        elif ftype == FrameType.IMU:
            counts = _counts_i4(data, q, 6)
            out.append(Imu(t, _IMU_FRAME_ID, None, _readonly(counts[:3] * GYRO_LSB_RPS),
                           _readonly(counts[3:] * ACCEL_LSB_MPS2), source))
        else:  # FrameType.SCAN_REQUEST, the only other type _walk accepts
            x, y, size = _SCAN_PAYLOAD.unpack_from(data, q)
            center = _readonly(np.array([x, y], dtype=np.int32) * POSITION_LSB_M)
            out.append(ScanRequest(t, center, float(np.uint32(size) * POSITION_LSB_M), source))
    return out


def _build_records(data: bytes, positions: list[int], types: list[int]) -> list[Record]:
    buf = np.frombuffer(data, dtype=np.uint8)
    pos = np.asarray(positions, dtype=np.int64)
    typ = np.asarray(types, dtype=np.int64)
    per_frame = _RECORDS_PER_FRAME[typ]
    first = np.cumsum(per_frame) - per_frame  # index of each frame's first record in the output
    out: list[Record | None] = [None] * int(per_frame.sum())
    t_all = sliding_window_view(buf, 8)[pos + 6].view("<i8").ravel()

    for ftype in np.unique(typ).tolist():
        sel = typ == ftype
        p = pos[sel]
        t = t_all[sel].tolist()
        slots = first[sel].tolist()
        raw = sliding_window_view(buf, _EXPECTED_LEN[ftype])[p + HEADER_SIZE]  # (k, L) copy
        source = FRAME_SOURCES[FrameType(ftype)]
        if ftype == FrameType.ENCODERS:
            pos_rad = _readonly(raw.view("<i4") * JOINT_LSB_RAD)
            for s, ti, row in zip(slots, t, pos_rad, strict=True):
                out[s] = JointState(ti, JOINT_NAMES, row, source)
        elif ftype == FrameType.FEET:
            force = _readonly(raw.view("<i4").reshape(-1, 3) * FORCE_LSB_N)
            rows = iter(force)
            for s, ti in zip(slots, t, strict=True):
                for j, leg in enumerate(LEG_NAMES):
                    out[s + j] = FootForce(ti, leg, next(rows), source)
        elif ftype in (FrameType.LASER, FrameType.IR):
            f = raw.view(_RANGE_DTYPE).ravel()
            angles = _readonly(np.stack([f["pan"], f["tilt"]], axis=1) * JOINT_LSB_RAD)
            vals = zip(f["range"].tolist(), f["min"].tolist(), f["max"].tolist(),
                       f["fov"].tolist(), strict=True)
            frame_id = _RANGE_FRAME_IDS[source]
            for s, ti, ang, (r, lo, hi, fov) in zip(slots, t, angles, vals, strict=True):
                out[s] = JointState(ti, HEAD_JOINT_NAMES, ang, source)
                out[s + 1] = Range(ti, source, frame_id, r, lo, hi, fov, source)
        elif ftype == FrameType.IMU:
            counts = raw.view("<i4")
            gyro = _readonly(counts[:, :3] * GYRO_LSB_RPS)
            acc = _readonly(counts[:, 3:] * ACCEL_LSB_MPS2)
            for s, ti, g, a in zip(slots, t, gyro, acc, strict=True):
                out[s] = Imu(ti, _IMU_FRAME_ID, None, g, a, source)
        else:  # FrameType.SCAN_REQUEST, the only other type _walk accepts
            f = raw.view(_SCAN_DTYPE).ravel()
            center = _readonly(np.stack([f["x"], f["y"]], axis=1) * POSITION_LSB_M)
            size = (f["size"] * POSITION_LSB_M).tolist()
            for s, ti, c, sz in zip(slots, t, center, size, strict=True):
                out[s] = ScanRequest(ti, c, sz, source)
    return out  # type: ignore[return-value]  # every slot is filled: per_frame counts them


class StreamDecoder:
    """Incremental decoder of a serial byte stream, for any chunking of it.

    Parameters
    ----------
    name : str
        What the stream is (a file or port name), for error messages.

    Notes
    -----
    Resynchronisation: after garbage, a bad header CRC, a bad length or a bad frame CRC, the
    search for the next sync resumes at the byte after the rejected sync. Nothing but
    :class:`IngestError` is raised, and only for misuse (feeding a closed decoder or a non-bytes
    chunk); everything wrong with the bytes is counted in :attr:`stats`.
    """

    def __init__(self, name: str = "<stream>") -> None:
        self.name = name
        self._pending = bytearray()
        self._need = 0
        self._closed = False
        self._stats = DecodeStats()

    @property
    def stats(self) -> DecodeStats:
        """Return the counts so far (final once :meth:`close` has been called)."""
        return self._stats

    def _run(self, chunk: bytes | bytearray | memoryview, final: bool) -> list[Record]:
        if self._closed:
            raise IngestError(f"{self.name}: decoder already closed after byte "
                              f"{self._stats.bytes_total}; cannot take more data")
        try:
            # memoryview() first: bytes(5) would silently make five zero bytes.
            new = chunk if isinstance(chunk, bytes) else memoryview(chunk).tobytes()
        except TypeError:
            raise IngestError(f"{self.name}: expected a bytes-like chunk, got "
                              f"{type(chunk).__name__}") from None
        self._stats.bytes_total += len(new)
        if self._pending:
            self._pending += new
            if not final and len(self._pending) < self._need:
                return []
            data = bytes(self._pending)
        elif not final and len(new) < self._need:
            self._pending += new
            return []
        else:
            data = new
        positions: list[int] = []
        types: list[int] = []
        stop, need = _walk(data, 0, final, self._stats, positions, types)
        records = _build(data, positions, types)
        self._pending = bytearray(data[stop:])
        self._need = max(need - stop, 0)
        return records

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Record]:
        """Return the records completed by `chunk` (possibly none), in stream order."""
        return self._run(chunk, final=False)

    def close(self) -> list[Record]:
        """Return the records left in the buffered tail and finish the counts.

        A frame cut off by the end of the stream counts in ``stats.truncated_frames`` and its
        bytes in ``stats.bytes_skipped``. The decoder takes no data afterwards.
        """
        records = self._run(b"", final=True)
        self._closed = True
        return records


def decode_bytes(data: bytes | bytearray | memoryview,
                 name: str = "<bytes>") -> tuple[list[Record], DecodeStats]:
    """Return the records of a whole serial capture and the decoder's counts.

    Parameters
    ----------
    data : bytes-like
        The capture, from its first byte (it may begin and end mid-frame).
    name : str
        The capture's file name, for error messages.

    Returns
    -------
    records : list of Record
        In stream order; ``t_ns`` is the frame's robot timestamp.
    stats : DecodeStats
        Frames decoded and everything skipped.
    """
    dec = StreamDecoder(name)
    records = dec.feed(data)
    records.extend(dec.close())
    return records, dec.stats


def looks_like_serial(head: bytes | bytearray | memoryview) -> bool:
    """Return True if `head` (the first bytes of a file) holds a valid serial frame header.

    Any protocol version counts, so that a newer capture is recognised (and its frames counted
    as unknown) instead of being reported as an unknown format. The capture may begin
    mid-frame: the first sync whose header CRC is valid, and whose frame CRC is valid if the
    frame ends within `head`, decides. A few kilobytes of head are plenty.
    """
    try:
        data = bytes(head)
    except TypeError:
        return False
    n = len(data)
    p = data.find(SYNC)
    while 0 <= p and p + HEADER_SIZE <= n:
        length, hcrc = struct.unpack_from("<H8xH", data, p + 4)
        if binascii.crc_hqx(data[p:p + HEADER_SIZE - 2], _CRC_INIT) == hcrc:
            end = p + FRAME_OVERHEAD + length
            if length <= MAX_PAYLOAD and (
                    end > n
                    or binascii.crc_hqx(data[p:end - 2], _CRC_INIT)
                    == _U16.unpack_from(data, end - 2)[0]):
                return True
        p = data.find(SYNC, p + 1)
    return False
