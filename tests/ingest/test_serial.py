"""Tests of the serial protocol v1 codec and streaming decoder (aigtool.ingest.serial)."""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from aigtool.config import LEG_NAMES
from aigtool.errors import IngestError
from aigtool.ingest import serial as ser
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

DOC = Path(__file__).resolve().parents[2] / "docs" / "serial-protocol.md"
T0 = 1_000_000_000

# ---------------------------------------------------------------- helpers


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE straight from its definition, bit by bit (independent of binascii)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def same_value(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        return (a_arr.dtype == b_arr.dtype and a_arr.shape == b_arr.shape
                and bool(np.array_equal(a_arr, b_arr, equal_nan=True)))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def same_records(xs: list[Record], ys: list[Record]) -> bool:
    """Exact equality of record lists (dataclass __eq__ cannot compare numpy fields)."""
    if len(xs) != len(ys):
        return False
    for x, y in zip(xs, ys, strict=True):
        if type(x) is not type(y):
            return False
        for name in x.__dataclass_fields__:
            if not same_value(getattr(x, name), getattr(y, name)):
                return False
    return True


def decode(data: bytes) -> tuple[list[Record], ser.DecodeStats]:
    return ser.decode_bytes(data, "test.bin")


def stats_tuple(s: ser.DecodeStats) -> tuple[int, ...]:
    return (s.bytes_total, s.frames_decoded, s.bytes_skipped, s.crc_failures,
            s.header_crc_failures, s.unknown_frames, s.length_errors, s.truncated_frames)


def joint_state(t_ns: int, values: np.ndarray | list[float]) -> JointState:
    return JointState(t_ns, ser.JOINT_NAMES, np.asarray(values, dtype=np.float64), "encoders")


def feet(t_ns: int, forces: np.ndarray) -> list[Record]:
    return [FootForce(t_ns, leg, np.asarray(forces[i], dtype=np.float64), "feet")
            for i, leg in enumerate(LEG_NAMES)]


def example_stream() -> list[Record]:
    """A short, deterministic stream with one record group of every kind."""
    rng = np.random.default_rng(7)
    recs: list[Record] = [joint_state(T0, rng.uniform(-1.5, 1.5, 20))]
    recs += feet(T0 + 1, rng.uniform(-80, 80, (6, 3)))
    recs.append(Imu(T0 + 2, "imu_link", None, rng.uniform(-1, 1, 3), rng.uniform(-12, 12, 3),
                    "imu"))
    recs.append(Range(T0 + 3, "laser", "laser_link", 1.25, 0.2, 5.0, 0.0, "laser"))
    recs.append(Range(T0 + 4, "ir", "ir_link", 0.4, 0.1, 0.8, 0.05, "ir"))
    recs.append(ScanRequest(T0 + 5, np.array([1.5, -2.25]), 0.35, "scan_request"))
    return recs


# ---------------------------------------------------------------- constants and CRC


def test_joint_names_are_legs_times_joints_then_head() -> None:
    assert len(ser.JOINT_NAMES) == 20
    assert ser.JOINT_NAMES[:3] == ("LF_coxa", "LF_femur", "LF_tibia")
    assert ser.JOINT_NAMES[15:18] == ("RR_coxa", "RR_femur", "RR_tibia")
    assert ser.JOINT_NAMES[18:] == ("head_pan", "head_tilt")
    assert [n.split("_")[0] for n in ser.JOINT_NAMES[:18:3]] == list(LEG_NAMES)


def test_crc16_ccitt_false_vectors() -> None:
    assert ser.crc16(b"123456789") == 0x29B1  # the catalogue check value of CRC-16/CCITT-FALSE
    assert ser.crc16(b"") == 0xFFFF
    assert ser.crc16(b"\x00") == 0xE1F0
    assert crc16_bitwise(b"123456789") == 0x29B1


@given(st.binary(max_size=200))
def test_crc16_matches_the_bitwise_definition(data: bytes) -> None:
    assert ser.crc16(data) == crc16_bitwise(data)


# ---------------------------------------------------------------- exact wire bytes

IMU_HEX = ("a5 4c 01 05 18 00 00 ca 9a 3b 00 00 00 00 72 c8 10 27 00 00 e0 b1 ff ff 20 a1 07 00 "
           "10 27 00 00 e0 b1 ff ff 08 f8 0e 00 8c c2")
LASER_HEX = ("a5 4c 01 03 18 00 00 ca 9a 3b 00 00 00 00 86 39 a0 86 01 00 40 d8 f6 ff 00 00 c0 3f "
             "cd cc 4c 3e 00 00 a0 40 00 00 00 00 3f f2")
SCAN_HEX = ("a5 4c 01 81 0c 00 00 ca 9a 3b 00 00 00 00 3c 29 d4 30 00 00 78 ec ff ff ac 0d 00 00 "
            "30 a9")


def test_imu_frame_bytes() -> None:
    frame = ser.ImuFrame(T0, np.array([0.01, -0.02, 0.5]), np.array([0.1, -0.2, 9.81]))
    assert ser.encode_frame(frame) == bytes.fromhex(IMU_HEX)


def test_laser_frame_bytes() -> None:
    frame = ser.RangeFrame(T0, "laser", 0.1, -0.6, 1.5, 0.2, 5.0, 0.0)
    assert ser.encode_frame(frame) == bytes.fromhex(LASER_HEX)


def test_scan_request_frame_bytes() -> None:
    frame = ser.ScanRequestFrame(T0, np.array([1.25, -0.5]), 0.35)
    assert ser.encode_frame(frame) == bytes.fromhex(SCAN_HEX)


def test_header_layout_and_crcs() -> None:
    b = ser.encode_frame(ser.JointFrame(-5, np.arange(20) * 0.01))
    assert len(b) == 98 == ser.FRAME_OVERHEAD + ser.PAYLOAD_SIZES[ser.FrameType.ENCODERS]
    assert b[:2] == ser.SYNC
    version, ftype, length, t_ns, hcrc = struct.unpack_from("<BBHqH", b, 2)
    assert (version, ftype, length, t_ns) == (1, 0x01, 80, -5)
    assert hcrc == crc16_bitwise(b[:14])
    assert struct.unpack_from("<H", b, 96)[0] == crc16_bitwise(b[:96])
    assert list(struct.unpack_from("<20i", b, 16)) == [i * 10_000 for i in range(20)]


def test_doc_carries_the_same_test_vectors() -> None:
    if not DOC.exists():
        pytest.skip("docs/serial-protocol.md is not in this checkout")
    text = re.sub(r"\s+", " ", DOC.read_text(encoding="utf-8"))
    for hex_text in (IMU_HEX, LASER_HEX, SCAN_HEX):
        assert hex_text in text
    assert "0x29B1" in text and "CRC-16/CCITT-FALSE" in text


# ---------------------------------------------------------------- decoding each frame type


def test_decode_encoder_frame() -> None:
    counts = np.arange(-10, 10) * 123_457
    recs, stats = decode(ser.encode_frame(ser.JointFrame(42, counts * 1e-6)))
    assert stats.frames_decoded == 1 and stats.bytes_skipped == 0
    (js,) = recs
    assert isinstance(js, JointState)
    assert (js.t_ns, js.names, js.source) == (42, ser.JOINT_NAMES, "encoders")
    assert js.position_rad.dtype == np.float64
    assert np.array_equal(js.position_rad, counts * ser.JOINT_LSB_RAD)
    assert not js.position_rad.flags.writeable


def test_decode_foot_frame_gives_six_feet_in_leg_order() -> None:
    force = np.arange(18).reshape(6, 3) * 1.5 - 10.0
    recs, _ = decode(ser.encode_frame(ser.FootFrame(7, force)))
    assert [type(r) for r in recs] == [FootForce] * 6
    assert [r.leg for r in recs] == list(LEG_NAMES)  # type: ignore[union-attr]
    for i, r in enumerate(recs):
        assert isinstance(r, FootForce)
        assert (r.t_ns, r.source) == (7, "feet")
        assert np.array_equal(r.force_n, np.rint(force[i] / 1e-3) * ser.FORCE_LSB_N)


@pytest.mark.parametrize(("sensor", "frame_id"), [("laser", "laser_link"), ("ir", "ir_link")])
def test_decode_range_frame_gives_head_state_then_range(sensor: str, frame_id: str) -> None:
    frame = ser.RangeFrame(9, sensor, 0.25, -0.75, 0.6, 0.1, 0.8, 0.05)
    recs, _ = decode(ser.encode_frame(frame))
    head, rng = recs
    assert isinstance(head, JointState) and isinstance(rng, Range)
    assert (head.t_ns, head.names, head.source) == (9, ("head_pan", "head_tilt"), sensor)
    assert np.array_equal(head.position_rad, np.array([250_000, -750_000]) * 1e-6)
    assert (rng.t_ns, rng.sensor, rng.frame_id, rng.source) == (9, sensor, frame_id, sensor)
    f32 = [float(np.float32(v)) for v in (0.6, 0.1, 0.8, 0.05)]
    assert [rng.range_m, rng.min_range_m, rng.max_range_m, rng.field_of_view_rad] == f32


def test_decode_imu_frame() -> None:
    recs, _ = decode(bytes.fromhex(IMU_HEX))
    (imu,) = recs
    assert isinstance(imu, Imu)
    assert (imu.t_ns, imu.frame_id, imu.orientation_xyzw, imu.source) == (
        T0, "imu_link", None, "imu")
    assert np.array_equal(imu.angular_velocity_rps, np.array([10_000, -20_000, 500_000]) * 1e-6)
    assert np.array_equal(imu.linear_acceleration_mps2,
                          np.array([10_000, -20_000, 981_000]) * 1e-5)


def test_decode_scan_request_frame() -> None:
    recs, _ = decode(bytes.fromhex(SCAN_HEX))
    (req,) = recs
    assert isinstance(req, ScanRequest)
    assert (req.t_ns, req.source) == (T0, "scan_request")
    assert np.array_equal(req.center_xy_m, np.array([12_500, -5_000]) * 1e-4)
    assert req.size_m == 3_500 * 1e-4


def test_frame_records_matches_the_decoder() -> None:
    frame = ser.RangeFrame(3, "ir", 0.0, 0.1, 0.3, 0.1, 0.8, 0.0)
    assert same_records(ser.frame_records(frame), decode(ser.encode_frame(frame))[0])


def test_non_finite_float32_fields_round_trip_and_nan_is_canonical() -> None:
    frame = ser.RangeFrame(1, "laser", 0.0, 0.0, -math.inf, 0.2, math.inf, float("-nan"))
    b = ser.encode_frame(frame)
    assert b[16 + 8:16 + 24] == struct.pack("<ff", -math.inf, 0.2) + struct.pack(
        "<f", math.inf) + bytes.fromhex("0000c07f")
    rng = decode(b)[0][1]
    assert isinstance(rng, Range)
    assert rng.range_m == -math.inf and rng.max_range_m == math.inf
    assert math.isnan(rng.field_of_view_rad)


# ---------------------------------------------------------------- encode_records grouping


def test_encode_records_groups_and_round_trips_the_example() -> None:
    recs = example_stream()
    data = ser.encode_records(recs)
    sizes = [98, 90, 42, 42, 42, 30]
    assert len(data) == sum(sizes)
    out, stats = decode(data)
    assert stats_tuple(stats) == (len(data), 6, 0, 0, 0, 0, 0, 0)
    kinds = [type(r).__name__ for r in out]
    assert kinds == (["JointState"] + ["FootForce"] * 6 + ["Imu", "JointState", "Range",
                                                           "JointState", "Range", "ScanRequest"])
    # The range frames took their head angles from the 20-joint state.
    js = out[0]
    assert isinstance(js, JointState)
    for head in (out[8], out[10]):
        assert isinstance(head, JointState)
        assert np.array_equal(head.position_rad, js.position_rad[18:])
    assert ser.encode_records(out) == data


def test_head_state_before_a_range_gives_its_angles() -> None:
    recs: list[Record] = [
        joint_state(0, np.zeros(20)),
        JointState(5, ser.HEAD_JOINT_NAMES, np.array([0.5, -0.25]), "laser"),
        Range(5, "laser", "laser_link", 2.0, 0.25, 5.0, 0.0, "laser"),  # float32-exact values
    ]
    out, _ = decode(ser.encode_records(recs))
    assert same_records(out, recs)


@pytest.mark.parametrize("rec", [
    Transform(0, "odom", "base_link", np.zeros(3), np.array([0.0, 0, 0, 1])),
    Odometry(0, "odom", "base_link", np.zeros(3), np.array([0.0, 0, 0, 1])),
    LaserScan(0, "scan", -1.0, 0.1, 0.1, 30.0, np.ones(3)),
    PointCloud(0, "points", np.zeros((2, 3))),
])
def test_encode_records_refuses_types_the_line_does_not_carry(rec: Record) -> None:
    with pytest.raises(ValueError, match=f"record 0 is a {type(rec).__name__}"):
        ser.encode_records([rec])


def test_encode_records_refuses_bad_groupings() -> None:
    rng = Range(1, "laser", "laser_link", 1.0, 0.2, 5.0, 0.0, "laser")
    with pytest.raises(ValueError, match="no 20-joint JointState came before it"):
        ser.encode_records([rng])
    with pytest.raises(ValueError, match="six FootForce of t_ns=3"):
        ser.encode_records(feet(3, np.zeros((6, 3)))[:5])
    shuffled = feet(3, np.zeros((6, 3)))
    shuffled[0], shuffled[1] = shuffled[1], shuffled[0]
    with pytest.raises(ValueError, match="leg order"):
        ser.encode_records(shuffled)
    mixed_t = feet(3, np.zeros((6, 3)))[:5] + feet(4, np.zeros((6, 3)))[5:]
    with pytest.raises(ValueError, match="six FootForce"):
        ser.encode_records(mixed_t)
    head = JointState(1, ser.HEAD_JOINT_NAMES, np.zeros(2), "laser")
    with pytest.raises(ValueError, match="head-only JointState"):
        ser.encode_records([head])
    with pytest.raises(ValueError, match="joints"):
        ser.encode_records([JointState(1, ("a", "b"), np.zeros(2))])
    with pytest.raises(ValueError, match="has an orientation"):
        ser.encode_records([Imu(1, "imu_link", np.array([0.0, 0, 0, 1]), np.zeros(3),
                                np.zeros(3))])
    with pytest.raises(ValueError, match="expected 'imu_link'"):
        ser.encode_records([Imu(1, "imu", None, np.zeros(3), np.zeros(3))])
    with pytest.raises(ValueError, match="sensor 'sonar'"):
        ser.encode_records([joint_state(0, np.zeros(20)),
                            Range(1, "sonar", "x", 1.0, 0.0, 2.0)])
    with pytest.raises(ValueError, match="expected 'ir_link'"):
        ser.encode_records([joint_state(0, np.zeros(20)),
                            Range(1, "ir", "laser_link", 1.0, 0.0, 2.0)])


def test_encode_refuses_values_the_wire_cannot_hold() -> None:
    with pytest.raises(ValueError, match=r"encoder frame at t_ns=1: position_rad must be finite"):
        ser.encode_frame(ser.JointFrame(1, np.full(20, np.nan)))
    with pytest.raises(ValueError, match="outside the wire range"):
        ser.encode_frame(ser.JointFrame(1, np.full(20, 2200.0)))
    with pytest.raises(ValueError, match=r"shape \(20,\), got \(19,\)"):
        ser.encode_frame(ser.JointFrame(1, np.zeros(19)))
    with pytest.raises(ValueError, match="does not fit in int64"):
        ser.encode_frame(ser.JointFrame(2**63, np.zeros(20)))
    with pytest.raises(ValueError, match="t_ns must be an integer"):
        ser.encode_frame(ser.JointFrame(1.5, np.zeros(20)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="does not fit in float32"):
        ser.encode_frame(ser.RangeFrame(1, "laser", 0.0, 0.0, 1e39, 0.2, 5.0))
    with pytest.raises(ValueError, match="size_m"):
        ser.encode_frame(ser.ScanRequestFrame(1, np.zeros(2), -0.1))
    with pytest.raises(ValueError, match="cannot encode a str"):
        ser.encode_frame("frame")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="exceeds MAX_PAYLOAD"):
        ser.encode_raw_frame(0x42, 0, bytes(ser.MAX_PAYLOAD + 1))


def test_rounding_is_to_the_nearest_count_half_to_even() -> None:
    xs = np.array([0.00025, 0.00035])  # quotients by the LSB are exactly 2.5 and 3.5
    assert list(xs / ser.POSITION_LSB_M) == [2.5, 3.5]
    assert 5e-05 / ser.POSITION_LSB_M == 0.5
    recs, _ = decode(ser.encode_frame(ser.ScanRequestFrame(0, xs, 5e-05)))
    req = recs[0]
    assert isinstance(req, ScanRequest)
    assert np.array_equal(req.center_xy_m, np.array([2, 4]) * 1e-4)
    assert req.size_m == 0.0
    recs, _ = decode(ser.encode_frame(ser.ScanRequestFrame(0, np.array([0.12344, -0.12346]),
                                                           0.0)))
    req = recs[0]
    assert isinstance(req, ScanRequest)
    assert np.array_equal(req.center_xy_m, np.array([1234, -1235]) * 1e-4)


# ---------------------------------------------------------------- property: round trip

t_ns_st = st.integers(-(2**63), 2**63 - 1)
# float32 values (NaN and infinities included) and float64 values that round into float32.
f32_any = st.one_of(st.floats(width=32), st.floats(-3e38, 3e38))


def _arr(n: int, bound: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(st.floats(-bound, bound, allow_nan=False), min_size=n, max_size=n).map(
        lambda v: np.array(v, dtype=np.float64))


KINDS = ("joints", "feet", "laser", "ir", "head_laser", "imu", "scan")


@st.composite
def record_groups(draw: st.DrawFn, quantised: bool = False,
                  kinds: tuple[str, ...] = KINDS) -> list[Record]:
    """One record group that becomes one frame; values quantised on the wire grid if asked."""
    kind = draw(st.sampled_from(kinds))
    t = draw(t_ns_st)

    def vec(n: int, lsb: float, bound: float) -> np.ndarray:
        if quantised:
            c = draw(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=n, max_size=n))
            return np.array(c, dtype=np.float64) * lsb
        return draw(_arr(n, bound))

    def f32() -> float:
        v = draw(f32_any if not quantised else st.floats(width=32, allow_nan=False))
        return float(v)

    if kind == "joints":
        return [JointState(t, ser.JOINT_NAMES, vec(20, 1e-6, 2000.0), "encoders")]
    if kind == "feet":
        f = vec(18, 1e-3, 2e6).reshape(6, 3)
        return [FootForce(t, leg, f[i].copy(), "feet") for i, leg in enumerate(LEG_NAMES)]
    if kind in ("laser", "ir", "head_laser"):
        sensor = "ir" if kind == "ir" else "laser"
        r = Range(t, sensor, f"{sensor}_link", f32(), f32(), f32(), f32(), sensor)
        if kind == "head_laser" or quantised:
            return [JointState(t, ser.HEAD_JOINT_NAMES, vec(2, 1e-6, 2000.0), sensor), r]
        return [r]
    if kind == "imu":
        return [Imu(t, "imu_link", None, vec(3, 1e-6, 2000.0), vec(3, 1e-5, 2e4), "imu")]
    if quantised:
        c = draw(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=2, max_size=2))
        size = draw(st.integers(0, 2**32 - 1)) * 1e-4
        return [ScanRequest(t, np.array(c, dtype=np.float64) * 1e-4, size, "scan_request")]
    return [ScanRequest(t, draw(_arr(2, 2e5)), draw(st.floats(0, 4e5, allow_nan=False)),
                        "scan_request")]


@st.composite
def record_streams(draw: st.DrawFn, quantised: bool = False) -> list[Record]:
    first = draw(record_groups(quantised, kinds=("joints",)))
    rest = draw(st.lists(record_groups(quantised), max_size=8))
    return [r for g in [first, *rest] for r in g]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(record_streams())
def test_encode_decode_encode_is_byte_identical(recs: list[Record]) -> None:
    data = ser.encode_records(recs)
    out, stats = decode(data)
    assert stats.bytes_skipped == 0 and stats.crc_errors == 0
    assert ser.encode_records(out) == data
    assert same_records(ser.quantize_records(out), out)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(record_streams(quantised=True))
def test_decode_of_encode_is_identity_on_quantised_records(recs: list[Record]) -> None:
    out, stats = decode(ser.encode_records(recs))
    assert same_records(out, recs)
    assert stats.frames_decoded == sum(1 for r in recs if not isinstance(r, (FootForce, Range))
                                       ) + sum(1 for r in recs if isinstance(r, FootForce)) // 6


# ---------------------------------------------------------------- property: robustness


# Bytes of a decoded frame per record it yields (a range frame gives two, a foot frame six).
FRAME_BYTES_PER_RECORD = {"imu": 42, "laser": 21, "ir": 21, "encoders": 98, "feet": 15,
                          "scan_request": 30}


def frame_bytes(records: list[Record]) -> int:
    return sum(FRAME_BYTES_PER_RECORD[r.source] for r in records)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_any_bytes_give_records_or_counted_skips(data: bytes) -> None:
    out, stats = decode(data)
    assert stats.bytes_total == len(data)
    assert stats.unknown_frames == 0  # two matching CRC-16s by chance: not in 300 examples
    assert frame_bytes(out) + stats.bytes_skipped == len(data)
    assert isinstance(ser.looks_like_serial(data), bool)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=40),
                          st.sampled_from([bytes.fromhex(IMU_HEX), bytes.fromhex(LASER_HEX),
                                           ser.SYNC, ser.SYNC + b"\x01\x05"])), max_size=12),
       st.data())
def test_spliced_frames_and_junk_never_raise_and_account_for_every_byte(
        parts: list[bytes], data: st.DataObject) -> None:
    stream = bytearray(b"".join(parts))
    for _ in range(data.draw(st.integers(0, 3))):
        if stream:
            i = data.draw(st.integers(0, len(stream) - 1))
            stream[i] ^= 1 << data.draw(st.integers(0, 7))
    out, stats = decode(bytes(stream))
    assert stats.unknown_frames == 0
    assert frame_bytes(out) + stats.bytes_skipped == len(stream)


def test_misuse_raises_ingest_error() -> None:
    dec = ser.StreamDecoder("port0")
    dec.close()
    with pytest.raises(IngestError, match="port0: decoder already closed after byte 0"):
        dec.feed(b"\x00")
    with pytest.raises(IngestError, match="port1: expected a bytes-like chunk, got str"):
        ser.StreamDecoder("port1").feed("A5")  # type: ignore[arg-type]
    with pytest.raises(IngestError, match="x.bin: expected a bytes-like chunk, got int"):
        ser.decode_bytes(5, "x.bin")  # type: ignore[arg-type]


# ---------------------------------------------------------------- exact counts on constructed cases


def _pool() -> list[bytes]:
    """Frames of every type whose only 0xA5 byte is their first one (seeded, deterministic).

    With such frames, garbage free of 0xA5 and flips that make no 0xA5, no false sync can
    appear, so every count of a constructed stream is known exactly.
    """
    rng = np.random.default_rng(2024)
    pool: list[bytes] = []
    k = 0
    while len(pool) < 24:
        t = int(rng.integers(0, 2**40))
        kind = k % 6
        k += 1
        if kind == 0:
            b = ser.encode_frame(ser.JointFrame(t, rng.uniform(-2, 2, 20)))
        elif kind == 1:
            b = ser.encode_frame(ser.FootFrame(t, rng.uniform(-90, 90, (6, 3))))
        elif kind in (2, 3):
            pan, tilt, r = rng.uniform(-1, 1), rng.uniform(-1, 0), rng.uniform(0.2, 5)
            b = ser.encode_frame(ser.RangeFrame(t, "laser" if kind == 2 else "ir", float(pan),
                                                float(tilt), float(r), 0.2, 5.0, 0.0))
        elif kind == 4:
            b = ser.encode_frame(ser.ImuFrame(t, rng.uniform(-1, 1, 3), rng.uniform(-9, 9, 3)))
        else:
            b = ser.encode_frame(ser.ScanRequestFrame(t, rng.uniform(-5, 5, 2), 0.35))
        if 0xA5 not in b[1:]:
            pool.append(b)
    return pool


POOL = _pool()
POOL_RECORDS = [decode(b)[0] for b in POOL]
no_a5 = st.binary(max_size=30).map(lambda b: b.replace(b"\xa5", b"\x00"))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(POOL) - 1), no_a5), min_size=1, max_size=10),
       no_a5)
def test_garbage_between_frames_is_skipped_exactly(pieces: list[tuple[int, bytes]],
                                                   tail: bytes) -> None:
    stream = b"".join(g + POOL[i] for i, g in pieces) + tail
    out, stats = decode(stream)
    garbage = sum(len(g) for _, g in pieces) + len(tail)
    assert stats_tuple(stats) == (len(stream), len(pieces), garbage, 0, 0, 0, 0, 0)
    assert same_records(out, [r for i, _ in pieces for r in POOL_RECORDS[i]])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, len(POOL) - 1), min_size=1, max_size=8), st.data())
def test_a_flipped_bit_loses_exactly_its_frame(idx: list[int], data: st.DataObject) -> None:
    k = data.draw(st.integers(0, len(idx) - 1))
    frame = POOL[idx[k]]
    byte = data.draw(st.integers(0, len(frame) - 1))
    bit = data.draw(st.integers(0, 7))
    flipped = bytearray(frame)
    flipped[byte] ^= 1 << bit
    assume(byte == 0 or flipped[byte] != 0xA5)
    stream = b"".join(bytes(flipped) if j == k else POOL[i] for j, i in enumerate(idx))
    out, stats = decode(stream)
    # Sync destroyed: the frame is just skipped bytes. Header: the header CRC catches any single
    # bit. Payload or frame CRC: the frame CRC does.
    header_fail = int(2 <= byte < ser.HEADER_SIZE)
    frame_fail = int(byte >= ser.HEADER_SIZE)
    assert stats_tuple(stats) == (len(stream), len(idx) - 1, len(frame), frame_fail, header_fail,
                                  0, 0, 0)
    assert same_records(out, [r for j, i in enumerate(idx) if j != k for r in POOL_RECORDS[i]])


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, len(POOL) - 1), min_size=1, max_size=6), st.data())
def test_truncated_last_frame_is_counted_at_close(idx: list[int], data: st.DataObject) -> None:
    last = POOL[idx[-1]]
    keep = data.draw(st.integers(1, len(last) - 1))
    stream = b"".join(POOL[i] for i in idx[:-1]) + last[:keep]
    out, stats = decode(stream)
    truncated = int(keep >= 2)  # a lone 0xA5 is not yet a frame
    assert stats_tuple(stats) == (len(stream), len(idx) - 1, keep, 0, 0, 0, 0, truncated)
    assert same_records(out, [r for i in idx[:-1] for r in POOL_RECORDS[i]])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, len(POOL) - 1), min_size=2, max_size=6), st.data())
def test_capture_starting_mid_frame(idx: list[int], data: st.DataObject) -> None:
    first = POOL[idx[0]]
    cut = data.draw(st.integers(1, len(first) - 1))
    stream = first[cut:] + b"".join(POOL[i] for i in idx[1:])
    out, stats = decode(stream)
    assert stats_tuple(stats) == (len(stream), len(idx) - 1, len(first) - cut, 0, 0, 0, 0, 0)
    assert same_records(out, [r for i in idx[1:] for r in POOL_RECORDS[i]])
    assert ser.looks_like_serial(stream[:4096])


@settings(max_examples=100, deadline=None)
@given(st.integers(0, len(POOL) - 1), st.integers(ser.HEADER_SIZE, 97),
       st.lists(st.integers(0, len(POOL) - 1), min_size=1, max_size=4))
def test_good_frames_inside_a_cut_frame_are_found(a: int, cut: int, idx: list[int]) -> None:
    # Bytes lost on the line: frame a stops after `cut` bytes and the next frames follow at
    # once, inside the length frame a's header still claims. Resynchronising from the byte
    # after a's sync finds them.
    cut = min(cut, len(POOL[a]) - 1)
    rest = b"".join(POOL[i] for i in idx)
    stream = POOL[a][:cut] + rest
    out, stats = decode(stream)
    cut_frame_fails = int(len(POOL[a]) <= len(stream))  # else it is still truncated at the end
    assert stats_tuple(stats) == (len(stream), len(idx), cut, cut_frame_fails, 0, 0, 0,
                                  1 - cut_frame_fails)
    assert same_records(out, [r for i in idx for r in POOL_RECORDS[i]])


def test_unknown_types_and_versions_are_skipped_whole_and_counted() -> None:
    good = POOL[0] + POOL[1]
    v2 = ser.encode_raw_frame(ser.FrameType.ENCODERS, 5, bytes(80), version=2)
    new_type = ser.encode_raw_frame(0x42, 6, b"\x01\x02\x03")
    empty = ser.encode_raw_frame(0x06, 7, b"")
    stream = v2 + POOL[0] + new_type + empty + POOL[1]
    out, stats = decode(stream)
    assert stats_tuple(stats) == (len(stream), 2, 0, 0, 0, 3, 0, 0)
    assert same_records(out, decode(good)[0])
    assert ser.looks_like_serial(v2)


def _raw_header(version: int, ftype: int, length: int, t_ns: int = 0) -> bytes:
    head = ser.SYNC + struct.pack("<BBHq", version, ftype, length, t_ns)
    return head + struct.pack("<H", crc16_bitwise(head))


def test_wrong_length_for_a_known_type_is_a_length_error() -> None:
    body = _raw_header(1, ser.FrameType.IMU, 20) + bytes(20)
    bad = body + struct.pack("<H", crc16_bitwise(body))
    stream = bad + POOL[2]
    out, stats = decode(stream)
    assert stats_tuple(stats) == (len(stream), 1, len(bad), 0, 0, 0, 1, 0)
    assert same_records(out, POOL_RECORDS[2])


def test_oversized_length_does_not_swallow_the_following_frames() -> None:
    # A valid header claiming 60000 bytes: refused at once, the next frame decodes immediately.
    bad = _raw_header(2, 0x42, 60_000)
    dec = ser.StreamDecoder()
    assert dec.feed(bad) == []
    out = dec.feed(POOL[3])
    assert same_records(out, POOL_RECORDS[3])
    assert (dec.stats.length_errors, dec.stats.bytes_skipped) == (1, len(bad))


def test_corrupted_length_field_costs_only_its_frame_in_a_live_stream() -> None:
    broken = bytearray(POOL[0])
    broken[5] ^= 0x40  # length high byte: the frame would claim 16 kB more
    dec = ser.StreamDecoder()
    assert dec.feed(bytes(broken)) == []
    out: list[Record] = []
    for i in range(len(POOL[1])):
        out += dec.feed(POOL[1][i:i + 1])
        if i < len(POOL[1]) - 1:
            assert out == []
    assert same_records(out, POOL_RECORDS[1])
    assert (dec.stats.header_crc_failures, dec.stats.bytes_skipped) == (1, len(broken))


# ---------------------------------------------------------------- property: chunking


@st.composite
def messy_streams(draw: st.DrawFn) -> bytes:
    parts = draw(st.lists(st.one_of(st.sampled_from(POOL), st.binary(max_size=20),
                                    st.just(ser.SYNC)), max_size=10))
    stream = bytearray(b"".join(parts))
    for _ in range(draw(st.integers(0, 2))):
        if stream:
            stream[draw(st.integers(0, len(stream) - 1))] ^= 1 << draw(st.integers(0, 7))
    return bytes(stream)


@settings(max_examples=200, deadline=None)
@given(messy_streams(), st.lists(st.integers(0, 120), max_size=12))
def test_any_chunking_gives_the_same_records_and_stats(stream: bytes, cuts: list[int]) -> None:
    expected, expected_stats = decode(stream)
    bounds = sorted({min(c, len(stream)) for c in cuts} | {0, len(stream)})
    dec = ser.StreamDecoder()
    out: list[Record] = []
    for a, b in zip(bounds, bounds[1:], strict=False):
        out += dec.feed(memoryview(stream)[a:b])
    out += dec.close()
    assert same_records(out, expected)
    assert stats_tuple(dec.stats) == stats_tuple(expected_stats)


def test_one_byte_at_a_time_equals_whole_capture() -> None:
    stream = (b"junk" + ser.encode_records(example_stream()) + POOL[4][:20] + b"\xa5"
              + POOL[5] + POOL[0][:-1])
    expected, expected_stats = decode(stream)
    dec = ser.StreamDecoder()
    out: list[Record] = []
    for i in range(len(stream)):
        out += dec.feed(bytearray(stream[i:i + 1]))
    out += dec.close()
    assert same_records(out, expected)
    assert stats_tuple(dec.stats) == stats_tuple(expected_stats)
    assert expected_stats.frames_decoded == 7 and expected_stats.truncated_frames >= 1


# ---------------------------------------------------------------- format detection


def test_looks_like_serial() -> None:
    capture = ser.encode_records(example_stream())
    assert ser.looks_like_serial(capture[:4096])
    assert ser.looks_like_serial(capture[:20])  # header complete, frame not yet
    assert ser.looks_like_serial(b"boot ok\r\n" + capture)
    assert not ser.looks_like_serial(capture[:15])  # header incomplete: cannot tell
    assert not ser.looks_like_serial(b"")
    assert not ser.looks_like_serial(b"\x89MCAP0\r\n" + bytes(64))
    assert not ser.looks_like_serial(b"#ROSBAG V2.0\n" + bytes(64))
    assert not ser.looks_like_serial(b"SQLite format 3\x00" + bytes(64))
    bad_header = bytearray(capture[:98])
    bad_header[8] ^= 1
    assert not ser.looks_like_serial(bytes(bad_header))
    bad_frame = bytearray(capture[:98])
    bad_frame[50] ^= 1
    assert not ser.looks_like_serial(bytes(bad_frame))
