"""Encoding of LAURON serial protocol v1: typed frames and records -> frame bytes.

Every value is checked against its wire range (an error names the frame and the value), and
quantised to the protocol's least significant bits (docs/serial-protocol.md).
"""

from __future__ import annotations

import binascii
import math
import operator
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from aigtool.config import LEG_NAMES
from aigtool.ingest.records import FootForce, Imu, JointState, Range, Record, ScanRequest
from aigtool.ingest.serial.frames import (
    FootFrame,
    Frame,
    ImuFrame,
    JointFrame,
    RangeFrame,
    ScanRequestFrame,
)
from aigtool.ingest.serial.wire import (
    ACCEL_LSB_MPS2,
    CRC_INIT,
    F32_MAX,
    FOOT_PAYLOAD,
    FORCE_LSB_N,
    GYRO_LSB_RPS,
    HEAD_JOINT_NAMES,
    IMU_FRAME_ID,
    IMU_PAYLOAD,
    INT32_MAX,
    INT32_MIN,
    INT64_MAX,
    INT64_MIN,
    JOINT_LSB_RAD,
    JOINT_NAMES,
    JOINT_PAYLOAD,
    MAX_PAYLOAD,
    POSITION_LSB_M,
    PROTOCOL_VERSION,
    RANGE_FRAME_IDS,
    RANGE_PAYLOAD,
    RANGE_TYPES,
    SCAN_PAYLOAD,
    SYNC,
    SYNC_HDR,
    U16,
    UINT32_MAX,
    FrameType,
)


def _where(kind: str, t_ns: object) -> str:
    return f"{kind} frame at t_ns={t_ns}"


def _check_t_ns(t_ns: object, kind: str) -> int:
    """Return `t_ns` as a Python int, refusing non-integers and values outside int64."""
    try:
        value = operator.index(t_ns)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{_where(kind, t_ns)}: t_ns must be an integer, got "
                         f"{type(t_ns).__name__}") from None
    if not INT64_MIN <= value <= INT64_MAX:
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
    lo, hi = (0, UINT32_MAX) if unsigned else (INT32_MIN, INT32_MAX)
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
    if abs(x) > F32_MAX and not math.isinf(x):
        raise ValueError(f"{_where(kind, t_ns)}: {what} = {x!r} does not fit in float32")
    return x


def _frame_bytes(frame_type: int, t_ns: int, payload: bytes,
                 version: int = PROTOCOL_VERSION) -> bytes:
    """Return sync, header, header CRC, payload and frame CRC (arguments already checked)."""
    head = SYNC_HDR.pack(SYNC, version, frame_type, len(payload), t_ns)
    body = head + U16.pack(binascii.crc_hqx(head, CRC_INIT)) + payload
    return body + U16.pack(binascii.crc_hqx(body, CRC_INIT))


def _joint_frame(t_ns: object, flat: list[float]) -> bytes:
    counts = _counts(flat, JOINT_LSB_RAD, "position_rad", "encoder", t_ns)
    return _frame_bytes(FrameType.ENCODERS, _check_t_ns(t_ns, "encoder"),
                        JOINT_PAYLOAD.pack(*counts))


def _foot_frame(t_ns: object, flat: list[float]) -> bytes:
    counts = _counts(flat, FORCE_LSB_N, "force_n", "foot", t_ns)
    return _frame_bytes(FrameType.FEET, _check_t_ns(t_ns, "foot"), FOOT_PAYLOAD.pack(*counts))


def _range_frame(t_ns: object, sensor: str, pan_rad: float, tilt_rad: float, range_m: float,
                 min_range_m: float, max_range_m: float, field_of_view_rad: float) -> bytes:
    ftype = RANGE_TYPES.get(sensor)
    if ftype is None:
        raise ValueError(f"{_where('range', t_ns)}: sensor must be 'laser' or 'ir', got "
                         f"{sensor!r}")
    pan, tilt = _counts([pan_rad, tilt_rad], JOINT_LSB_RAD, "head angles", sensor, t_ns)
    payload = RANGE_PAYLOAD.pack(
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
    return _frame_bytes(FrameType.IMU, _check_t_ns(t_ns, "IMU"), IMU_PAYLOAD.pack(*gyro, *acc))


def _scan_frame(t_ns: object, center_xy_m: ArrayLike, size_m: float) -> bytes:
    kind = "scan request"
    x, y = _counts(_floats(center_xy_m, (2,), "center_xy_m", kind, t_ns), POSITION_LSB_M,
                   "center_xy_m", kind, t_ns)
    (size,) = _counts([size_m], POSITION_LSB_M, "size_m", kind, t_ns, unsigned=True)
    return _frame_bytes(FrameType.SCAN_REQUEST, _check_t_ns(t_ns, kind),
                        SCAN_PAYLOAD.pack(x, y, size))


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
    if rec.sensor not in RANGE_TYPES:
        raise ValueError(f"encode_records: record {index} is a Range of sensor {rec.sensor!r}; "
                         "the serial line carries only 'laser' and 'ir'")
    if rec.frame_id != RANGE_FRAME_IDS[rec.sensor]:
        raise ValueError(f"encode_records: record {index} ({rec.sensor} Range) has frame_id "
                         f"{rec.frame_id!r}, expected {RANGE_FRAME_IDS[rec.sensor]!r}")
    return _range_frame(rec.t_ns, rec.sensor, pan_rad, tilt_rad, rec.range_m, rec.min_range_m,
                        rec.max_range_m, rec.field_of_view_rad)


def _foot_group_frame(group: Sequence[Record], index: int) -> bytes:
    """Return the foot frame of six FootForce (LEG_NAMES order, one t_ns) from `index` on."""
    first = group[0]
    forces: list[float] = []
    for leg, g in zip(LEG_NAMES, group, strict=False):
        if not isinstance(g, FootForce) or g.leg != leg or g.t_ns != first.t_ns:
            break
        forces += _floats(g.force_n, (3,), f"force_n of {leg}", "foot", first.t_ns)
    if len(forces) != 18:
        got = [(type(g).__name__, getattr(g, "leg", None), getattr(g, "t_ns", None))
               for g in group]
        raise ValueError(f"encode_records: records {index}.. must be six FootForce of "
                         f"t_ns={first.t_ns} in leg order {LEG_NAMES}, got {got}")
    return _foot_frame(first.t_ns, forces)


def _imu_record_frame(rec: Imu, index: int) -> bytes:
    if rec.orientation_xyzw is not None:
        raise ValueError(f"encode_records: record {index} (Imu) has an orientation; "
                         "LAURON's inertial box sends none")
    if rec.frame_id != IMU_FRAME_ID:
        raise ValueError(f"encode_records: record {index} (Imu) has frame_id "
                         f"{rec.frame_id!r}, expected {IMU_FRAME_ID!r}")
    return _imu_frame(rec.t_ns, rec.angular_velocity_rps, rec.linear_acceleration_mps2)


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
            out.append(_foot_group_frame(recs[i:i + 6], i))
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
            out.append(_imu_record_frame(rec, i))
            i += 1
            continue
        if isinstance(rec, ScanRequest):
            out.append(_scan_frame(rec.t_ns, rec.center_xy_m, rec.size_m))
            i += 1
            continue
        raise ValueError(f"encode_records: record {i} is a {type(rec).__name__}, which the "
                         "serial protocol does not carry")
    return b"".join(out)
