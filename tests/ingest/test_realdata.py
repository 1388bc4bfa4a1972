"""Every file of ../shared/realdata opens (or is refused in one line) with the expected content.

Expected values come from ../shared/realdata/SOURCES.md, which lists counts, durations and
quirks; where the files say otherwise (noted inline) the files win. Skipped when ../shared is
not there.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.describe import describe_log
from aigtool.ingest.detect import detect_format, open_log
from aigtool.ingest.records import Imu, JointState, LaserScan, Odometry, Transform

ROOT = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata"


@pytest.fixture(scope="module")
def real() -> Path:
    if not ROOT.is_dir():
        pytest.skip("../shared/realdata is not available")
    return ROOT


# path, format, messages, duration s (rounded as SOURCES.md gives it), {topic: count}
EXPECTED: list[tuple[str, str, int, float, dict[str, int]]] = [
    ("ros2/rosbag2_talker_sqlite3", "ros2", 20, 4.531,
     {"/topic": 10, "/rosout": 10, "/parameter_events": 0}),
    ("ros2/rosbag2_talker_mcap", "ros2", 20, 4.531,
     {"/topic": 10, "/rosout": 10, "/parameter_events": 0}),
    ("ros2/rosbag2_cdr_test_sqlite3", "ros2", 7, 0.151, {"/test_topic": 3, "/array_topic": 4}),
    ("ros2/rosbag2_cdr_test_mcap", "ros2", 7, 0.151, {"/test_topic": 3, "/array_topic": 4}),
    # SOURCES.md: start 2623 ns, duration 411 ns (metadata.yaml); the files span 1000-2998 ns.
    ("ros2/rosbag2_wbag_mcap_split", "ros2", 6074, 1.998e-6,
     {"AAA": 804, "HHH": 726, "GGG": 731}),
    ("ros2/rosbag2_only_topics_single_file/only_topics.mcap", "mcap", 7, 0.007,
     {"/parameter_events": 7, "/rosout": 0, "/events/write_split": 0}),
    ("ros2/plotjuggler_rosbag2_test/rosbag2_test", "ros2", 4695, 62.56,
     {"/imu": 1565, "/pose": 1565, "/battery": 1565, "/rosout": 0, "/parameter_events": 0}),
    ("ros2/rosbags_rs_test_bag_sqlite3", "ros2", 188, 18.7, {"/test/sensor_msgs/imu": 2}),
    ("ros2/rosbags_rs_test_bag_mcap", "ros2", 188, 18.7, {"/test/sensor_msgs/imu": 2}),
    ("ros1/cartographer_b0-2014-07-21-12-42-53-short.bag", "ros1", 2704, 9.995,
     {"horizontal_laser_2d": 345, "vertical_laser_2d": 385, "imu": 1974}),
    ("ros1/navigation_robot_pose_ekf_gps_data.bag", "ros1", 12303, 37.985,
     {"/joint_states": 380, "/imu/data": 316, "/imu_data": 316, "/encoder": 380, "/gps": 95,
      "/fix": 95, "/tf": 3034}),
    ("ros1/robot_localization_test1.bag", "ros1", 16806, 395.3,
     {"/imu/data": 11865, "/husky_velocity_controller/odom": 3952, "/fix": 989}),
    ("ros1/robot_localization_test2.bag", "ros1", 6121, 61.2,
     {"/imu/data": 3061, "/jackal_velocity_controller/odom": 3060}),
    ("ros1/scan_tools_laser_scan_matcher_demo.bag", "ros1", 360, 35.8, {"/scan": 360}),
    ("ros1/plotjuggler_fake_joint_state.bag", "ros1", 2725, 2.72, {"/fake_joints_state": 2725}),
    ("ros1/rosbagjs_example.bag", "ros1", 8647, 21.7, {"/tf": 2688, "/tf_static": 1,
                                                       "/rosout": 10}),
    ("ros1/rosbagjs_example-bz2.bag", "ros1", 8647, 21.7, {"/tf": 2688, "/tf_static": 1}),
    ("ros1/rosbagjs_example-lz4.bag", "ros1", 8647, 21.7, {"/tf": 2688, "/tf_static": 1}),
    ("ros1/rosbagjs_no-messages.bag", "ros1", 0, 0.0, {}),
    ("ros1/rosbag2_bag_v2_test_bag.bag", "ros1", 5,
     0.269, {"/rosout": 3, "/test_topic": 1, "/test_topic2": 1}),
    ("ros1/rosbag2_bag_v2_test_bag_multiple_connections.bag", "ros1", 6, 10.624,
     {"/int_test_topic": 2, "/test_topic": 2, "/rosout": 2}),
    ("ros1/grid_map_demos_grid_map.bag", "ros1", 1, 0.0, {"/grid_map": 1}),
    ("derived/ros2/husky_test1_mcap_zstd", "ros2", 16806, 395.3, {"/imu/data": 11865}),
    ("derived/ros2/husky_test1_sqlite3_zstd_file", "ros2", 16806, 395.3, {"/imu/data": 11865}),
    ("derived/ros2/husky_test1_sqlite3_zstd_message", "ros2", 16806, 395.3,
     {"/imu/data": 11865}),
    ("derived/ros2/turtlesim_mcap", "ros2", 3264, 21.7, {"/tf": 2688, "/tf_static": 1}),
    ("derived/mcap_variants/turtle_lz4.mcap", "mcap", 3264, 21.7, {"/tf": 2688}),
    ("derived/mcap_variants/turtle_zstd.mcap", "mcap", 3264, 21.7, {"/tf": 2688}),
    ("derived/mcap_variants/turtle_unchunked.mcap", "mcap", 3264, 21.7, {"/tf": 2688}),
    ("derived/mcap_variants/turtle_noindex.mcap", "mcap", 3264, 21.7, {"/tf": 2688}),
]

REFUSED = {
    "ros1/scan_tools_laser_scan_sparsifier_demo_v1.2.bag": "ROS bag format 1.2",
    "terrain/laspy_simple.las": "not a log: LAS/LAZ point cloud (use it as a survey",
    "terrain/laspy_simple.laz": "not a log: LAS/LAZ point cloud (use it as a survey",
    "terrain/laspy_autzen_trim.laz": "not a log: LAS/LAZ point cloud (use it as a survey",
    "pointcloud/ndt_omp_251370668.pcd": "not a log: PCD point cloud (use it as a survey",
    "pointcloud/ndt_omp_251371071.pcd": "not a log: PCD point cloud (use it as a survey",
}


def _decimals(x: float) -> int:
    text = repr(x)
    return len(text.split(".")[1]) if "." in text and "e" not in text else 9


@pytest.mark.parametrize(("name", "fmt", "count", "duration", "topics"), EXPECTED,
                         ids=[e[0].split("/")[-1] for e in EXPECTED])
def test_log_opens_with_the_expected_content(real: Path, name: str, fmt: str, count: int,
                                             duration: float, topics: dict[str, int]) -> None:
    p = real / name
    assert detect_format(p) == fmt
    with open_log(p) as log:
        assert log.message_count == count
        assert sum(1 for _ in log.message_times()) == count
        counts = {t.name: t.count for t in log.topics}
        for topic, n in topics.items():
            assert counts.get(topic, 0) == n, topic
        span = 0.0
        if log.start_ns is not None and log.end_ns is not None:
            span = (log.end_ns - log.start_ns) / 1e9
        assert span == pytest.approx(duration, abs=0.6 * 10 ** -_decimals(duration) + 1e-9)


def test_every_file_is_covered(real: Path) -> None:
    listed = {e[0] for e in EXPECTED} | set(REFUSED)
    on_disk = set()
    for p in real.rglob("*"):
        if p.is_file() and p.name != "SOURCES.md":
            rel = p.relative_to(real)
            bag = next((x for x in listed if str(rel).startswith(x + "/")), None)
            on_disk.add(bag or str(rel))
    assert on_disk == listed


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_not_logs_are_refused_in_one_line(real: Path, name: str) -> None:
    with pytest.raises(IngestError) as info:
        describe_log(real / name)
    assert str(info.value).startswith(f"{real / name}: {REFUSED[name]}")
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------- quirks

def test_talker_quirk_rosbags_returns_nothing_we_return_all(real: Path) -> None:
    from rosbags.rosbag2 import Reader

    for name in ("rosbag2_talker_sqlite3", "rosbag2_talker_mcap"):
        with Reader(real / "ros2" / name) as r:
            assert sum(1 for _ in r.messages()) == 0  # the quirk, as SOURCES.md reports it
        with open_log(real / "ros2" / name) as log:
            assert sum(1 for _ in log.message_times()) == 20
            assert log.start_ns == 1585866235112411371


def test_scan_matcher_index_data_quirk(real: Path) -> None:
    from rosbags.rosbag1 import Reader

    p = real / "ros1" / "scan_tools_laser_scan_matcher_demo.bag"
    with pytest.raises(AssertionError), Reader(p):
        pass
    with open_log(p) as log:
        scans = list(log.records())
    assert len(scans) == 360 and all(isinstance(s, LaserScan) for s in scans)
    s = scans[0]
    assert isinstance(s, LaserScan)
    assert (s.frame_id, s.ranges_m.size) == ("laser", 681)
    assert s.angle_min_rad == pytest.approx(-2.086, abs=1e-3)
    finite = s.ranges_m[np.isfinite(s.ranges_m)]
    assert 0.0 <= finite.min() and finite.max() <= 5.6 + 1e-6


def test_fake_joint_state_padding_quirk(real: Path) -> None:
    with open_log(real / "ros1" / "plotjuggler_fake_joint_state.bag") as log:
        recs = list(log.records())
    assert len(recs) == 2725
    js = recs[0]
    assert isinstance(js, JointState)
    assert js.names == tuple(f"joint_{i}" for i in range(6))
    assert np.all(js.position_rad == js.position_rad[0])


def test_cartographer_multi_echo_and_imu(real: Path) -> None:
    with open_log(real / "ros1" / "cartographer_b0-2014-07-21-12-42-53-short.bag") as log:
        recs = list(log.records())
        assert log.start_ns is not None and log.start_ns // 10**9 == 1405946577
    scans = [r for r in recs if isinstance(r, LaserScan)]
    imus = [r for r in recs if isinstance(r, Imu)]
    assert (len(scans), len(imus)) == (730, 1974)
    assert {s.ranges_m.size for s in scans} == {1079}
    assert scans[0].angle_min_rad == pytest.approx(-2.352, abs=1e-3)
    assert {i.frame_id for i in imus} == {"imu_link"}
    rate = (len(imus) - 1) / ((imus[-1].t_ns - imus[0].t_ns) / 1e9)
    assert rate == pytest.approx(197, abs=3)


def test_navigation_bag(real: Path) -> None:
    rep = describe_log(real / "ros1" / "navigation_robot_pose_ekf_gps_data.bag")
    assert len(rep.topics) == 24
    used = {g: [t.name for t in ts] for g, ts in rep.used().items()}
    assert used == {"joint states": ["/joint_states"], "IMU": ["/imu/data", "/imu_data"],
                    "TF": ["/tf"], "odometry": ["/encoder", "/gps"]}
    custom = [t for t in rep.topics if t.msgtype.startswith("clearpath_base/")]
    assert len(custom) == 6 and all(t.definition == "log" for t in custom)
    with open_log(real / "ros1" / "navigation_robot_pose_ekf_gps_data.bag") as log:
        recs = list(log.records())
    js = [r for r in recs if isinstance(r, JointState)]
    assert len(js) == 380 and {r.position_rad.size for r in js} == {4}
    assert all(np.all(r.position_rad == 0) for r in js)
    imu = [r for r in recs if isinstance(r, Imu) and r.source == "/imu/data"]
    assert np.median([r.linear_acceleration_mps2[2] for r in imu]) == pytest.approx(1.0, abs=0.1)
    odo = [r for r in recs if isinstance(r, Odometry) and r.source == "/encoder"]
    assert {(o.parent, o.child) for o in odo} == {("odom_combined", "base_footprint")}
    assert sum(isinstance(r, Transform) for r in recs) >= 3034


def test_robot_localization_frames(real: Path) -> None:
    with open_log(real / "ros1" / "robot_localization_test1.bag") as log:
        recs = list(log.records())
    imu = [r for r in recs if isinstance(r, Imu)]
    odo = [r for r in recs if isinstance(r, Odometry)]
    assert (len(imu), len(odo)) == (11865, 3952)
    assert {i.frame_id for i in imu} == {"imu_link"}
    assert {(o.parent, o.child) for o in odo} == {("odom", "base_link")}
    # Mounted rotated: gravity appears on +y.
    assert np.median([i.linear_acceleration_mps2[1] for i in imu]) == pytest.approx(9.8, abs=0.3)
    with open_log(real / "ros1" / "robot_localization_test2.bag") as log:
        assert log.start_ns is not None and abs(log.start_ns / 1e9 - 47.58) < 0.01


def test_plotjuggler_rosbag2_v2_values(real: Path) -> None:
    with open_log(real / "ros2" / "plotjuggler_rosbag2_test" / "rosbag2_test") as log:
        assert log.detail.startswith("rosbag2 v2, sqlite3 storage")
        every = list(log.records())
    # its /pose topic (geometry_msgs/PoseStamped on topics.pose) is a body pose
    poses = [r for r in every if isinstance(r, Odometry)]
    assert poses and all(r.source == "/pose" and r.child == "" for r in poses)
    recs = [r for r in every if not isinstance(r, Odometry)]
    assert len(recs) == 1565 and {r.frame_id for r in recs} == {"hello_world"}  # type: ignore
    assert recs[0].linear_acceleration_mps2.tolist() == [151.0, 152.0, 153.0]  # type: ignore
    rate = (len(recs) - 1) / ((recs[-1].t_ns - recs[0].t_ns) / 1e9)
    assert rate == pytest.approx(25, abs=0.1)


def test_cdr_test_types_are_listed_not_a_crash(real: Path) -> None:
    # SOURCES.md says the db3 carries no definitions; it does (message_definitions table).
    for name in ("rosbag2_cdr_test_sqlite3", "rosbag2_cdr_test_mcap"):
        rep = describe_log(real / "ros2" / name)
        assert {t.name: (t.definition, bool(t.use)) for t in rep.topics} == {
            "/test_topic": ("log", False), "/array_topic": ("log", False)}


def test_grid_map_custom_type_and_odd_stamp(real: Path) -> None:
    rep = describe_log(real / "ros1" / "grid_map_demos_grid_map.bag")
    (t,) = rep.topics
    assert t.msgtype == "grid_map_msgs/msg/GridMap" and not t.use
    assert rep.start_ns is not None and rep.start_ns // 10**9 == 4117995776


def test_multiple_connections_and_v2_test_bag(real: Path) -> None:
    with open_log(real / "ros1" / "rosbag2_bag_v2_test_bag_multiple_connections.bag") as log:
        assert sum(t.connections for t in log.topics) == 5 and len(log.topics) == 3


def key(rec: Any) -> tuple[Any, ...]:
    return tuple(tuple(v.tolist()) if isinstance(v, np.ndarray) else v
                 for k, v in dataclasses.asdict(rec).items())


def raw(log: Any) -> list[tuple[int, str, bytes]]:
    topic = {c.key: c.topic for c in log.connections}
    return [(t, topic[k], bytes(d)) for t, k, d in log._raw()]


def test_husky_is_the_same_in_ros1_and_every_ros2_layout(real: Path) -> None:
    with open_log(real / "ros1" / "robot_localization_test1.bag") as a, \
            open_log(real / "derived" / "ros2" / "husky_test1_mcap_zstd") as b:
        assert [key(r) for r in a.records()] == [key(r) for r in b.records()]
        reference = raw(b)
    for name in ("husky_test1_sqlite3_zstd_file", "husky_test1_sqlite3_zstd_message"):
        with open_log(real / "derived" / "ros2" / name) as log:
            assert raw(log) == reference


def test_turtle_variants_hold_the_same_messages(real: Path) -> None:
    with open_log(real / "derived" / "ros2" / "turtlesim_mcap") as log:
        reference = raw(log)
        tf = [r for r in log.records() if isinstance(r, Transform)]
    for name in ("lz4", "zstd", "unchunked", "noindex"):
        with open_log(real / "derived" / "mcap_variants" / f"turtle_{name}.mcap") as log:
            assert raw(log) == reference, name
    assert {(t.parent, t.child) for t in tf if not t.static} == {("world", "turtle1"),
                                                                  ("world", "turtle2")}
    assert all(math.isfinite(float(t.translation_m[0])) for t in tf)


def test_rosbagjs_compressions_agree_with_each_other_and_rosbags(real: Path) -> None:
    from rosbags.rosbag1 import Reader

    ref = None
    for name in ("rosbagjs_example.bag", "rosbagjs_example-bz2.bag", "rosbagjs_example-lz4.bag"):
        with open_log(real / "ros1" / name) as log:
            ours = raw(log)
        with Reader(real / "ros1" / name) as r:
            theirs = [(t, c.topic, bytes(d)) for c, t, d in r.messages()]
        assert sorted(ours) == sorted(theirs)
        assert ref is None or ours == ref
        ref = ours


def test_info_opens_every_log(real: Path) -> None:
    cfg = Config()
    for name, fmt, count, _d, _t in EXPECTED:
        if count > 300:
            continue  # the big ones are read above; keep this pass quick
        rep = describe_log(real / name, cfg=cfg)
        assert (rep.format, rep.message_count) == (fmt, count)
