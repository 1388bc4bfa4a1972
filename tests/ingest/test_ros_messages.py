"""ROS message <-> Record mapping: rules, fast decoders against rosbags', encoders, clouds."""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.ingest.mcapfile import McapLog
from aigtool.ingest.rawbatch import RawBatch
from aigtool.ingest.records import FootForce, Imu, JointState, LaserScan, Range, Transform
from aigtool.ingest.ros import reader as ros_reader
from aigtool.ingest.ros.classify import classify
from aigtool.ingest.ros.encode import encode_records, topic_for
from aigtool.ingest.ros.fast import wrench_decoder
from aigtool.ingest.ros.generic import cloud_points, record_from_object
from aigtool.ingest.ros.names import (
    FAST_TYPES,
    IMU,
    JOINT_STATE,
    LASER_SCAN,
    MULTI_ECHO,
    ODOMETRY,
    POINT_CLOUD2,
    RANGE,
    TF1_MESSAGE,
    TF_MESSAGE,
    WRENCH_STAMPED,
    norm_frame,
    norm_topic,
    normalize_msgtype,
    ros1_msgtype,
)
from aigtool.ingest.ros.reader import RosConnection, RosLogReader, make_decoder, make_decoders
from aigtool.ingest.ros.typestore import TypeResolver, builtin_store, one_line
from aigtool.ingest.ros.wire import DecodeError
from aigtool.ingest.table import Rows

DATA = Path(__file__).resolve().parents[1] / "data"
SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata"


@pytest.fixture(scope="module")
def shared() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared/realdata is not available")
    return SHARED


def assert_same(a: Any, b: Any) -> None:
    """Records equal field by field (arrays by value, NaN equal to NaN)."""
    assert type(a) is type(b), (a, b)
    if isinstance(a, str):
        assert a == b
        return
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x is not None and y is not None, f.name
            assert np.asarray(x).dtype == np.float64, f.name
            assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True), f.name
        elif isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), f.name
        else:
            assert x == y, (f.name, x, y)


def one(out: Any) -> Any:
    """The single record a decoder gave (failing on a skip reason)."""
    assert not isinstance(out, str), out
    (rec,) = out
    return rec


def assert_same_output(fast: Any, slow: Any) -> None:
    if isinstance(fast, str) or isinstance(slow, str):
        assert fast == slow
        return
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        assert_same(a, b)


def generic_output(conn: RosConnection, data: bytes, log_ns: int, cfg: Config,
                   resolver: TypeResolver, *, leg: str | None = None) -> Any:
    """What rosbags' deserialiser and the object mapping make of one message."""
    res = resolver.resolve(conn.msgtype, conn.definition, conn.definition_format,
                           conn.digest if conn.encoding == "ros1" else "")
    assert res.store is not None
    des = res.store.deserialize_cdr if conn.encoding == "cdr" else res.store.deserialize_ros1
    msg = des(data, conn.msgtype)
    t = norm_topic(conn.topic)
    sensor = ("laser" if t == norm_topic(cfg.topics.laser)
              else "ir" if t == norm_topic(cfg.topics.ir) else None)
    return record_from_object(conn.msgtype, msg, conn.topic, log_ns, leg=leg, sensor=sensor,
                                 static=t == norm_topic(cfg.topics.tf_static))


def compare_fast_with_rosbags(log: Any, cfg: Config) -> dict[str, int]:
    """Decode every mapped message both ways; return messages compared per type."""
    resolver = TypeResolver(log.ros_version)
    conns = {c.key: c for c in log.connections}
    decoders = {k: make_decoder(c, cfg, resolver) for k, c in conns.items()}
    done: dict[str, int] = {}
    for log_ns, key, data in log._raw():
        dec, _usage, resolved = decoders[key]
        conn = conns[key]
        if dec is None or conn.msgtype not in FAST_TYPES or done.get(conn.msgtype, 0) >= 150:
            continue
        assert resolved is not None and resolved.standard, conn
        assert_same_output(dec(data, log_ns), generic_output(conn, data, log_ns, cfg, resolver))
        if conn.msgtype == WRENCH_STAMPED:
            # The leg from a foot topic: compare the values too.
            fast, _batch = wrench_decoder(conn.topic, "LF", conn.encoding == "cdr")
            assert_same_output(fast(data, log_ns),
                               generic_output(conn, data, log_ns, cfg, resolver, leg="LF"))
        done[conn.msgtype] = done.get(conn.msgtype, 0) + 1
    return done


# ---------------------------------------------------------------- classification

def test_classify_rules() -> None:
    cfg = Config()
    assert classify("/laser/range", RANGE, cfg).text == "Range laser (by topic)"
    assert classify("laser/range", RANGE, cfg).text == "Range laser (by topic)"
    assert classify("/ir/range", RANGE, cfg).text == "Range ir (by topic)"
    assert "radiation_type" in classify("/sonar", RANGE, cfg).text
    assert classify("/foot/RM/wrench", WRENCH_STAMPED, cfg).text == "FootForce RM (by topic)"
    assert "frame_id" in classify("/wrench", WRENCH_STAMPED, cfg).text
    assert classify("/tf_static", TF_MESSAGE, cfg).text == "Transform (static)"
    assert classify("/tf", TF1_MESSAGE, cfg).text == "Transform"
    assert classify("/h", MULTI_ECHO, cfg).text == "LaserScan (first echo)"
    u = classify("/chatter", "std_msgs/msg/String", cfg)
    assert not u.record and "not a type aigtool maps" in u.reason


def test_foot_topic_pattern_follows_config() -> None:
    cfg = Config()
    cfg.topics.foot_wrench = "/lauron/{leg}_foot/force"
    assert classify("/lauron/LF_foot/force", WRENCH_STAMPED, cfg).record == "FootForce"
    assert classify("/lauron/LF_foot/force", WRENCH_STAMPED, cfg).detail.startswith("LF")
    assert "frame_id" in classify("/lauron/XX_foot/force", WRENCH_STAMPED, cfg).detail


def test_normalize_names() -> None:
    assert normalize_msgtype("sensor_msgs/Imu") == "sensor_msgs/msg/Imu"
    assert normalize_msgtype("sensor_msgs/msg/Imu") == "sensor_msgs/msg/Imu"
    assert ros1_msgtype("sensor_msgs/msg/Imu") == "sensor_msgs/Imu"
    assert norm_frame("/laser") == "laser"
    assert norm_frame("laser") == "laser"


# ---------------------------------------------------------------- fast decoders vs rosbags

def test_fast_decoders_match_rosbags_on_the_rosbags_rs_bag() -> None:
    cfg = Config()
    cfg.topics.laser = "/test/sensor_msgs/range"  # so that the Range gives a record
    log = McapLog(DATA / "rosbags_rs_test_bag_mcap" / "test_bag_mcap.mcap", cfg)
    done = compare_fast_with_rosbags(log, cfg)
    assert set(done) == {JOINT_STATE, WRENCH_STAMPED, RANGE, IMU, TF_MESSAGE,
                         ODOMETRY, LASER_SCAN, MULTI_ECHO}
    assert all(n == 2 for n in done.values())


@pytest.mark.parametrize("name", [
    "ros1/robot_localization_test2.bag",  # Imu, Odometry
    "ros1/plotjuggler_fake_joint_state.bag",  # JointState with velocity and effort
    "ros1/rosbagjs_example-lz4.bag",  # tf/tfMessage, tf2_msgs/TFMessage
    "ros1/scan_tools_laser_scan_matcher_demo.bag",  # LaserScan
    "ros2/rosbags_rs_test_bag_sqlite3",
])
def test_fast_decoders_match_rosbags_on_real_logs(shared: Path, name: str) -> None:
    from aigtool.ingest.detect import open_log

    cfg = Config()
    with open_log(shared / name, cfg=cfg) as log:
        done = compare_fast_with_rosbags(log, cfg)
    assert done and sum(done.values()) > 0


def test_fast_multi_echo_matches_rosbags_on_cartographer(shared: Path) -> None:
    from aigtool.ingest.rosbag1 import Rosbag1Log

    cfg = Config()
    log = Rosbag1Log(shared / "ros1" / "cartographer_b0-2014-07-21-12-42-53-short.bag", cfg)
    resolver = TypeResolver(1)
    conns = {c.key: c for c in log.connections}
    seen = 0
    for log_ns, key, data in log._raw():
        conn = conns[key]
        if conn.msgtype != MULTI_ECHO:
            continue
        dec, _, _ = make_decoder(conn, cfg, resolver)
        assert dec is not None
        fast = dec(data, log_ns)
        assert_same_output(fast, generic_output(conn, data, log_ns, cfg, resolver))
        assert one(fast).ranges_m.shape == (1079,)
        seen += 1
        if seen == 3:  # one object per beam makes the rosbags side slow
            break
    assert seen == 3


def _cdr_range(variance: bool, radiation: int = 1, stamp: tuple[int, int] = (5, 6)) -> bytes:
    body = struct.pack("<4siII8s", b"\x00\x01\x00\x00", *stamp, 8, b"ir_link\x00")
    body += bytes([radiation]) + b"\x00\x00\x00" + struct.pack("<4f", 0.5, 0.1, 0.8, 0.25)
    return body + (struct.pack("<f", 0.01) if variance else b"")


@pytest.mark.parametrize("variance", [False, True])
def test_range_decodes_with_and_without_jazzy_variance(variance: bool) -> None:
    cfg = Config()
    conn = RosConnection(1, "/ir/range", RANGE, "cdr")
    dec, usage, _ = make_decoder(conn, cfg, TypeResolver(2))
    assert dec is not None and usage.detail == "ir (by topic)"
    rec = one(dec(_cdr_range(variance), 99))
    assert rec == Range(5_000_000_006, "ir", "ir_link", 0.25, 0.10000000149011612,
                        0.800000011920929, 0.5, "/ir/range")


def test_range_sensor_from_radiation_type_elsewhere() -> None:
    cfg = Config()
    conn = RosConnection(1, "/other", RANGE, "cdr")
    dec, _, _ = make_decoder(conn, cfg, TypeResolver(2))
    assert dec is not None
    assert one(dec(_cdr_range(False, radiation=1), 0)).sensor == "ir"
    skip = dec(_cdr_range(False, radiation=0), 0)
    assert isinstance(skip, str) and "ULTRASOUND" in skip


def test_zero_stamp_takes_the_log_time() -> None:
    conn = RosConnection(1, "/ir/range", RANGE, "cdr")
    dec, _, _ = make_decoder(conn, Config(), TypeResolver(2))
    assert dec is not None
    assert one(dec(_cdr_range(False, stamp=(0, 0)), 1234)).t_ns == 1234


def test_nonstandard_definition_goes_the_generic_way() -> None:
    # A Range with an extra field in front: the fast layout would be wrong.
    text = ("std_msgs/Header header\nuint32 extra\nuint8 radiation_type\nfloat32 field_of_view\n"
            "float32 min_range\nfloat32 max_range\nfloat32 range\n" + "=" * 80
            + "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
            + "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
    conn = RosConnection(1, "/laser/range", RANGE, "cdr", text, "ros2msg")
    resolver = TypeResolver(2)
    dec, _, resolved = make_decoder(conn, Config(), resolver)
    assert resolved is not None and not resolved.standard and resolved.source == "log"
    data = struct.pack("<4siII5s3xIB3x4f", b"\x00\x01\x00\x00", 1, 0, 5, b"head\x00", 77, 1,
                       0.1, 0.2, 5.0, 1.5)
    assert dec is not None
    rec = one(dec(data, 0))
    assert (rec.sensor, rec.frame_id, rec.range_m) == ("laser", "head", 1.5)


def test_type_without_definition_is_undecodable() -> None:
    conn = RosConnection(1, "/x", RANGE, "cdr")
    res = TypeResolver(2).resolve("my_msgs/msg/Thing", "", "")
    assert res.store is None and res.source == "none" and "no message definition" in res.problem
    # A standard type without a definition falls back to the built-in store.
    assert TypeResolver(2).resolve(conn.msgtype, "", "").source == "built-in"


def test_imu_without_orientation() -> None:
    rec = Imu(7, "imu_link", None, np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0]), "/imu")
    for cdr in (True, False):
        (out,) = list(encode_records([rec], Config(), cdr=cdr))
        conn = RosConnection(1, "/imu", IMU, "cdr" if cdr else "ros1")
        dec, _, _ = make_decoder(conn, Config(), TypeResolver(2 if cdr else 1))
        assert dec is not None
        back = one(dec(out.data, 0))
        assert back.orientation_xyzw is None
        assert_same(back, dataclasses.replace(rec, source="/imu"))


def test_truncated_message_raises_for_the_reader_to_count() -> None:
    conn = RosConnection(1, "/imu", IMU, "cdr")
    dec, _, _ = make_decoder(conn, Config(), TypeResolver(2))
    rec = Imu(7, "imu_link", None, np.zeros(3), np.zeros(3))
    (out,) = list(encode_records([rec], Config(), cdr=True))
    assert dec is not None
    with pytest.raises((struct.error, DecodeError)):
        dec(out.data[:40], 0)


# ---------------------------------------------------------------- encoders

def _all_kinds() -> list[Any]:
    from synthetic import synthetic_records

    return synthetic_records(1.2)


@pytest.mark.parametrize("cdr", [True, False])
def test_encoders_write_what_rosbags_writes(cdr: bool) -> None:
    store = builtin_store(2 if cdr else 1)
    seen = set()
    for out in encode_records(_all_kinds(), Config(), cdr=cdr):
        msg = (store.deserialize_cdr(out.data, out.msgtype) if cdr
               else store.deserialize_ros1(out.data, out.msgtype))
        ser = store.serialize_cdr(msg, out.msgtype) if cdr else store.serialize_ros1(
            msg, out.msgtype)
        assert bytes(ser) == out.data, out.msgtype
        seen.add(out.msgtype)
    assert seen == {JOINT_STATE, WRENCH_STAMPED, RANGE, IMU, TF_MESSAGE,
                    ODOMETRY, LASER_SCAN, POINT_CLOUD2}


@pytest.mark.parametrize("cdr", [True, False])
def test_encode_then_decode_gives_the_records_back(cdr: bool) -> None:
    cfg = Config()
    recs = [r for r in _all_kinds() if type(r).__name__ != "ScanRequest"]
    resolver = TypeResolver(2 if cdr else 1)
    back: list[Any] = []
    for out in encode_records(recs, cfg, cdr=cdr):
        conn = RosConnection(1, out.topic, out.msgtype, "cdr" if cdr else "ros1")
        dec, _, _ = make_decoder(conn, cfg, resolver)
        assert dec is not None
        got = dec(out.data, out.t_ns)
        assert not isinstance(got, str)
        back.extend(got)
    assert len(back) == len(recs)
    for a, b in zip(back, recs, strict=True):
        assert_same(a, dataclasses.replace(b, source=a.source))


_finite = st.floats(-1e6, 1e6, allow_nan=False, width=64)


@settings(max_examples=60, deadline=None)
@given(t=st.integers(1, (2**31 - 1) * 10**9),
       names=st.lists(st.text("abcxyz_", min_size=1, max_size=8), min_size=0, max_size=5),
       frame=st.text("abcdefgh_/", max_size=12), vals=st.lists(_finite, min_size=9, max_size=9),
       cdr=st.booleans())
def test_round_trip_property(t: int, names: list[str], frame: str, vals: list[float],
                             cdr: bool) -> None:
    cfg = Config()
    frame = frame.lstrip("/")
    pos = np.array(vals[: len(names)], dtype=np.float64)
    recs: list[Any] = [
        FootForce(t, "RR", np.array(vals[:3])),
        Imu(t, frame, np.array(vals[:4]), np.array(vals[4:7]), np.array(vals[6:9])),
        Range(t, "laser", frame, float(np.float32(vals[0])), 0.25, 4.5, 0.125),
    ]
    if names:
        recs.append(JointState(t, tuple(names), pos))
    resolver = TypeResolver(2 if cdr else 1)
    for rec, out in zip(recs, encode_records(recs, cfg, cdr=cdr), strict=True):
        conn = RosConnection(1, out.topic, out.msgtype, "cdr" if cdr else "ros1")
        dec, _, _ = make_decoder(conn, cfg, resolver)
        assert dec is not None
        assert_same(one(dec(out.data, 0)), dataclasses.replace(rec, source=out.topic))


@pytest.mark.parametrize(("t_ns", "cdr"), [(2**31 * 10**9, True), (-1, False),
                                           (2**32 * 10**9, False)])
def test_times_outside_ros_time_are_refused(t_ns: int, cdr: bool) -> None:
    rec = FootForce(t_ns, "LF", np.zeros(3))
    with pytest.raises(ValueError, match="outside the time range of ROS"):
        list(encode_records([rec], Config(), cdr=cdr))


def test_transforms_of_one_time_share_a_tf_message() -> None:
    a = Transform(5, "base_link", "imu_link", np.zeros(3), np.array([0, 0, 0, 1.0]), True)
    b = Transform(5, "base_link", "head", np.ones(3), np.array([0, 0, 0, 1.0]), True)
    c = Transform(6, "odom", "base_link", np.ones(3), np.array([0, 0, 0, 1.0]), False)
    outs = list(encode_records([a, b, c], Config(), cdr=True))
    assert [(o.topic, o.t_ns) for o in outs] == [("/tf_static", 5), ("/tf", 6)]


def test_scan_requests_have_no_ros_message() -> None:
    from aigtool.ingest.records import ScanRequest

    assert list(encode_records([ScanRequest(1, np.zeros(2), 0.3)], Config(), cdr=True)) == []
    with pytest.raises(TypeError):
        topic_for(ScanRequest(1, np.zeros(2), 0.3), Config())


# ---------------------------------------------------------------- point clouds

def _cloud(dtype: str, big: bool, pad: int, rows: int) -> tuple[list[Any], bytes, int, int]:
    code = {"f4": 7, "f8": 8, "i2": 3}[dtype]
    size = np.dtype(dtype).itemsize
    step = 4 + 3 * size + 2  # a leading intensity field and trailing padding
    fields = [("intensity", 0, 7, 1), ("x", 4, code, 1), ("y", 4 + size, code, 1),
              ("z", 4 + 2 * size, code, 1)]
    width = 4
    row_step = width * step + pad
    order = ">" if big else "<"
    buf = bytearray(rows * row_step)
    k = 0
    for r in range(rows):
        for c in range(width):
            off = r * row_step + c * step
            struct.pack_into(order + "f", buf, off, 99.0)
            vals = (k, -k, 2 * k)
            fmt = order + {"f4": "3f", "f8": "3d", "i2": "3h"}[dtype]
            struct.pack_into(fmt, buf, off + 4, *vals)
            k += 1
    return fields, bytes(buf), step, row_step


@pytest.mark.parametrize("dtype", ["f4", "f8", "i2"])
@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("pad", [0, 6])
def test_cloud_points_any_type_offset_endianness_and_row_padding(dtype: str, big: bool,
                                                                 pad: int) -> None:
    fields, data, step, row_step = _cloud(dtype, big, pad, rows=2)
    pts = cloud_points(fields, big, step, row_step, 2, 4, data)
    k = np.arange(8, dtype=np.float64)
    assert pts.dtype == np.float64 and pts.shape == (8, 3)
    assert np.array_equal(pts, np.stack([k, -k, 2 * k], axis=1))


def test_cloud_points_drop_non_finite() -> None:
    data = struct.pack("<9f", 1, 2, 3, math.nan, 0, 0, 4, 5, math.inf)
    fields = [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)]
    pts = cloud_points(fields, False, 12, 36, 1, 3, data)
    assert pts.tolist() == [[1.0, 2.0, 3.0]]


@pytest.mark.parametrize(("fields", "step", "row", "match"), [
    ([("x", 0, 7, 1), ("y", 4, 7, 1)], 12, 36, "no z field"),
    ([("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 99, 1)], 12, 36, "unknown datatype"),
    ([("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 10, 7, 1)], 12, 36, "exceeds point_step"),
    ([("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)], 12, 48, "need"),
])
def test_cloud_points_reject_bad_layouts(fields: list[Any], step: int, row: int,
                                         match: str) -> None:
    with pytest.raises(DecodeError, match=match):
        cloud_points(fields, False, step, row, 2, 3, bytes(36))


def test_laser_scan_record_from_multi_echo_without_echo_is_nan() -> None:
    class Echo:
        def __init__(self, e: list[float]) -> None:
            self.echoes = np.array(e, dtype=np.float32)

    class Stamp:
        sec, nanosec = 1, 0

    class Header:
        stamp, frame_id = Stamp(), "/laser"

    class Msg:
        header = Header()
        angle_min, angle_increment, range_min, range_max = -1.0, 0.5, 0.1, 10.0
        ranges = [Echo([1.5, 2.0]), Echo([]), Echo([3.0])]

    rec = one(record_from_object(MULTI_ECHO, Msg(), "/h", 0))
    assert isinstance(rec, LaserScan) and rec.frame_id == "laser"
    assert np.array_equal(rec.ranges_m, [1.5, math.nan, 3.0], equal_nan=True)


def _cdr_range_big_endian(radiation: int = 1, stamp: tuple[int, int] = (5, 6)) -> bytes:
    body = struct.pack(">4siII8s", b"\x00\x00\x00\x00", *stamp, 8, b"ir_link\x00")
    body += bytes([radiation]) + b"\x00\x00\x00" + struct.pack(">4f", 0.5, 0.1, 0.8, 0.25)
    return body


def test_big_endian_cdr_goes_to_the_generic_decoder_with_the_same_result() -> None:
    conn = RosConnection(1, "/ir/range", RANGE, "cdr")
    dec, _, _ = make_decoder(conn, Config(), TypeResolver(2))
    assert dec is not None
    little = one(dec(_cdr_range(False), 99))
    big = one(dec(_cdr_range_big_endian(), 99))
    assert big == little


# ---------------------------------------------------------------- batch decoding

def _batch_messages(cdr: bool) -> list[tuple[str, str, int, bytes]]:
    """Messages of the four batched types: (topic, type, log time, bytes), in log order.

    Two layouts on one JointState topic (legs, head), legs by frame on one wrench topic, an
    Imu without orientation now and then, zero stamps, and a few messages that do not decode
    (cut short) or that the decoder skips (a foot frame that names no leg).
    """
    from aigtool.config import LEG_NAMES
    from aigtool.robot.kinematics import LEG_JOINT_NAMES

    cfg = Config()
    rng = np.random.default_rng(3)
    recs: list[Any] = []
    for i in range(120):
        t = 0 if i % 17 == 0 else 1_000_000_000 + 10_000_000 * i
        recs.append(JointState(t, LEG_JOINT_NAMES, rng.normal(size=len(LEG_JOINT_NAMES))))
        recs.append(JointState(t, ("head_pan", "head_tilt"), rng.normal(size=2)))
        recs += [FootForce(t, leg, rng.normal(size=3) * 40) for leg in LEG_NAMES]
        recs.append(Range(t, "laser", "laser_link", float(rng.uniform(0.1, 3)), 0.05, 4.0,
                          0.01))
        recs.append(Imu(t, "imu_link", None if i % 5 else rng.normal(size=4),
                        rng.normal(size=3), rng.normal(size=3)))
    out = []
    for k, m in enumerate(encode_records(recs, cfg, cdr=cdr)):
        topic, data = m.topic, m.data
        if m.msgtype == WRENCH_STAMPED:
            topic = "/feet"  # the leg comes from the frame id
            if k % 97 == 0:
                data = data.replace(b"_foot", b"_hand")
        if k % 89 == 0:
            data = data[:len(data) // 2]
        out.append((topic, m.msgtype, m.t_ns or 5, data))
    return out


class _FakeLog(RosLogReader):
    format = "fake"

    def __init__(self, msgs: list[tuple[str, str, int, bytes]], cdr: bool) -> None:
        super().__init__(Path("fake"), Config())
        self.ros_version = 2 if cdr else 1
        topics = sorted({(t, ty) for t, ty, _, _ in msgs})
        key = {tt: i + 1 for i, tt in enumerate(topics)}
        self.connections = [RosConnection(key[tt], tt[0], tt[1], "cdr" if cdr else "ros1")
                            for tt in topics]
        self._msgs = [(log_ns, key[(t, ty)], data) for t, ty, log_ns, data in msgs]
        self._finish_open("fake", None, None, len(msgs))

    def _raw(self) -> Any:
        return iter(self._msgs)


def _one_by_one(log: _FakeLog) -> tuple[list[Any], dict[str, Any], list[str]]:
    """Records, usage and notes as a message-by-message loop makes them (the reference)."""
    resolver = TypeResolver(log.ros_version)
    decs = {c.key: make_decoder(c, log.cfg, resolver)[0] for c in log.connections}
    topic = {c.key: c.topic for c in log.connections}
    recs: list[Any] = []
    seen: dict[int, int] = {}
    usage: dict[str, Any] = {}
    first_fail: dict[int, tuple[int, int, int, str]] = {}
    for log_ns, key, data in log._msgs:
        index = seen.get(key, 0)
        seen[key] = index + 1
        made, skipped = usage.setdefault(topic[key], [0, {}])
        try:
            out = decs[key](data, log_ns)  # type: ignore[misc]
        except Exception as exc:  # noqa: BLE001
            out = "undecodable"
            n, i, t, text = first_fail.get(key, (0, index, log_ns, one_line(exc)))
            first_fail[key] = (n + 1, i, t, text)
        if isinstance(out, str):
            skipped[out] = skipped.get(out, 0) + 1
            continue
        usage[topic[key]][0] += 1
        recs.extend(out)
    notes = [f"{n} message(s) on {topic[k]} could not be decoded (first: message {i} at log "
             f"time {t} ns: {text})" for k, (n, i, t, text) in first_fail.items()]
    return recs, {k: (v[0], v[1]) for k, v in usage.items()}, notes


@pytest.mark.parametrize("cdr", [True, False])
@pytest.mark.parametrize("block", [ros_reader.BLOCK_MESSAGES, 100, 7])
def test_batch_decoding_gives_the_records_of_one_by_one_decoding(
        cdr: bool, block: int, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ros_reader, "BLOCK_MESSAGES", block)
    log = _FakeLog(_batch_messages(cdr), cdr)
    want, want_usage, want_notes = _one_by_one(log)
    got = list(log.records())
    assert len(got) == len(want) > 1000
    for a, b in zip(got, want, strict=True):
        assert_same(a, b)
    assert {k: (u.records, dict(u.skipped)) for k, u in log.usage.items()} == want_usage
    assert log.defects.notes == want_notes and len(want_notes) >= 3


def _raw_batch(datas: list[bytes], log_ns: list[int]) -> tuple[RawBatch, np.ndarray]:
    """Return messages as the batch decoder takes them: a RawBatch and the places of all."""
    raw = RawBatch.from_messages([(t, 1, d) for t, d in zip(log_ns, datas, strict=True)])
    return raw, np.arange(len(datas), dtype=np.int64)


@pytest.mark.parametrize("cdr", [True, False])
def test_batch_decoder_takes_what_shares_the_first_layout(cdr: bool) -> None:
    msgs = [m for m in _batch_messages(cdr) if m[1] == JOINT_STATE]
    conn = RosConnection(1, "/joint_states", JOINT_STATE, "cdr" if cdr else "ros1")
    dec, batch, _, _ = make_decoders(conn, Config(), TypeResolver(2 if cdr else 1))
    assert dec is not None and batch is not None
    taken, parts = batch(*_raw_batch([m[3] for m in msgs], [m[2] for m in msgs]))
    assert all(isinstance(p, Rows) for p in parts)  # columns, records made on demand
    got = [rec for rows in parts for rec in rows]
    assert len(taken) == len(got) > len(msgs) // 2
    assert len(set(taken.tolist())) == len(taken)
    for i, rec in zip(taken.tolist(), got, strict=True):
        _, _, log_ns, data = msgs[i]
        assert_same(rec, one(dec(data, log_ns)))
        assert isinstance(rec, JointState) and not rec.position_rad.flags.writeable


def test_a_batch_left_to_the_one_by_one_decoder() -> None:
    # Frame ids of one size that differ: the layout bytes disagree, nothing is taken.
    conn = RosConnection(1, "/ir/range", RANGE, "cdr")
    dec, batch, _, _ = make_decoders(conn, Config(), TypeResolver(2))
    assert batch is not None
    datas = [_cdr_range(False).replace(b"ir_link", b"ir_lin" + bytes([65 + i % 26]))
             for i in range(40)]
    taken, parts = batch(*_raw_batch(datas, [0] * len(datas)))
    got = [rec for rows in parts for rec in rows]
    assert len(taken) == len(got) == 2  # the two like the first (A, A)
