"""`aigtool info`: text and JSON reports, sensors used and ignored, defects, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from synthetic import synthetic_records

from aigtool.commands.info import command
from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.describe import describe_log, find_gaps, report_json
from aigtool.ingest.records import Imu
from aigtool.ingest.ros.encode import encode_records, ros2_definition
from aigtool.ingest.ros.names import IMU
from aigtool.ingest.writers import write_log

DATA = Path(__file__).resolve().parents[1] / "data"


def run(*args: str) -> str:
    result = CliRunner().invoke(command, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def mcap_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("info")
    return write_log(synthetic_records(12.0), d / "walk.mcap", "mcap", cfg=Config())


def test_text_report(mcap_log: Path) -> None:
    out = run(str(mcap_log))
    lines = out.splitlines()
    assert lines[0] == str(mcap_log)
    assert lines[1].startswith("  format    mcap (MCAP, profile ros2, ")
    assert "  start     1000000000 ns (1970-01-01 00:00:01.000 UTC)" in lines
    assert "  duration  11.990 s" in lines
    row = next(line for line in lines if line.lstrip().startswith("/joint_states"))
    assert row.split()[1:5] == ["sensor_msgs/msg/JointState", "600", "50.0", "Hz"]
    assert "  laser / IR ranges: /ir/range, /laser/range" in lines
    feet = next(line for line in lines if line.startswith("  foot forces: "))
    assert feet.count("/foot/") == 6
    for group in ("laser scans: /scan", "point clouds: /points", "joint states: /joint_states",
                  "IMU: /imu/data", "TF: /tf, /tf_static", "odometry: /odom"):
        assert f"  {group}" in lines
    assert lines[-1] == "defects: none"


def test_json_report(mcap_log: Path) -> None:
    data = json.loads(run(str(mcap_log), "--json"))
    assert data["format"] == "mcap" and data["message_count"] > 0
    topics = {t["name"]: t for t in data["topics"]}
    assert topics["/laser/range"]["count"] == 1200
    assert topics["/laser/range"]["rate_hz"] == pytest.approx(100.0)
    assert topics["/ir/range"]["rate_hz"] == pytest.approx(10.0)
    assert topics["/foot/RR/wrench"]["use"] == "FootForce RR (by topic)"
    assert topics["/tf_static"]["messages_used"] == 1
    assert set(data["sensors"]) == {"laser / IR ranges", "laser scans", "point clouds",
                                    "foot forces", "joint states", "IMU", "TF", "odometry"}
    assert data["ignored"] == {}
    assert data["defects"] == {"bytes_skipped": 0, "crc_errors": 0, "frames_decoded": 0,
                               "time_backwards": 0, "gap_count": 0, "gaps": [], "notes": []}


def test_ignored_topics_say_why() -> None:
    rep = describe_log(DATA / "rosbags_rs_test_bag_mcap")
    ignored = {t.name: t.reason for t in rep.ignored()}
    assert ignored["/test/std_msgs/string"] == "std_msgs/msg/String is not a type aigtool maps"
    assert ignored["/test/geometry_msgs/wrench_stamped"] == (
        "frame_id 'test_frame' is not '{leg}_foot' and the topic is not a foot topic")
    assert "ULTRASOUND" in ignored["/test/sensor_msgs/range"]
    used = {g: [t.name for t in ts] for g, ts in rep.used().items()}
    assert used["laser scans"] == ["/test/sensor_msgs/laser_scan",
                                   "/test/sensor_msgs/multi_echo_laser_scan"]
    assert used["point clouds"] == ["/test/sensor_msgs/point_cloud2"]


def test_talker_counts_with_the_qos_quirk() -> None:
    data = json.loads(run(str(DATA / "rosbag2_talker_sqlite3"), "--json"))
    assert data["message_count"] == 20
    assert {t["name"]: t["count"] for t in data["topics"]} == {
        "/topic": 10, "/rosout": 10, "/parameter_events": 0}
    assert data["sensors"] == {}


def test_gaps_and_stamps_going_backwards(tmp_path: Path) -> None:
    from mcap.writer import Writer

    # IMU at 50 Hz with a 2 s hole, and one header stamp older than the one before.
    recs = [Imu(1_000_000_000 + k * 20_000_000, "imu_link", None, np.zeros(3), np.zeros(3))
            for k in range(400) if not 100 <= k < 200]
    p = tmp_path / "g.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        sid = w.register_schema(IMU, "ros2msg", ros2_definition(IMU)[0].encode())
        cid = w.register_channel("/imu/data", "cdr", sid)
        for i, out in enumerate(encode_records(recs, Config(), cdr=True)):
            stamp_out = out if i != 250 else next(encode_records(
                [recs[i - 5]], Config(), cdr=True))
            w.add_message(cid, log_time=out.t_ns, data=stamp_out.data, publish_time=out.t_ns)
        w.finish()
    data = json.loads(run(str(p), "--json"))
    d = data["defects"]
    assert d["time_backwards"] == 1
    assert d["gap_count"] == 1
    assert d["gaps"][0]["topic"] == "/imu/data"
    assert d["gaps"][0]["seconds"] == pytest.approx(2.02)
    text = run(str(p))
    assert "  header stamps going backwards: 1" in text
    assert "  gaps > 1 s on a topic: 1" in text


def test_gap_rule_ignores_slow_topics() -> None:
    one_hz = np.arange(10, dtype=np.int64) * 1_001_000_000
    assert find_gaps("/battery", one_hz) == []
    holes = np.array([0, 10**8, 2 * 10**8, 15 * 10**8], dtype=np.int64)
    (g,) = find_gaps("/x", holes)
    assert (g.from_ns, g.to_ns) == (2 * 10**8, 15 * 10**8)


def test_serial_capture_with_garbage(tmp_path: Path) -> None:
    p = write_log(synthetic_records(2.0), tmp_path / "c.serial", "serial", cfg=Config())
    data = bytearray(p.read_bytes())
    data[500] ^= 0xFF  # one damaged frame
    q = tmp_path / "damaged.serial"
    q.write_bytes(b"\x00garbage" + bytes(data))
    rep = report_json(describe_log(q))
    assert rep["format"] == "serial"
    assert rep["defects"]["bytes_skipped"] > 8 and rep["defects"]["crc_errors"] >= 1
    assert {t["name"] for t in rep["topics"]} >= {"encoders", "feet", "laser", "ir", "imu"}
    frames = {t["name"]: t["count"] for t in rep["topics"]}
    assert frames["feet"] in (99, 100) and frames["laser"] in (199, 200)
    assert "laser / IR ranges" in rep["sensors"]
    text = run(str(q))
    assert "FRAME" in text and "  CRC errors: " in text


@pytest.mark.parametrize(("content", "reason"), [
    (b"LASF" + bytes(400), "not a log: LAS/LAZ point cloud (use it as a survey with "
                           "`aigtool metrics --survey`)"),
    (b"#ROSRECORD V1.2\n" + bytes(40), "ROS bag format 1.2 (#ROSRECORD V1.2) is not supported"),
])
def test_refusals_are_one_line(tmp_path: Path, content: bytes, reason: str) -> None:
    p = tmp_path / "x.dat"
    p.write_bytes(content)
    with pytest.raises(IngestError) as info:
        CliRunner().invoke(command, [str(p)], catch_exceptions=False)
    assert str(info.value).startswith(f"{p}: {reason}")
    assert "\n" not in str(info.value)


def test_error_line_and_exit_code_through_the_cli(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from aigtool.cli import COMMANDS, main

    if "info" not in COMMANDS:
        pytest.skip("`info` is not registered in aigtool/cli.py yet")
    with pytest.raises(SystemExit) as exc:
        main(["info", str(tmp_path / "missing.mcap")])
    assert exc.value.code == 1
    assert capsys.readouterr().err == f"Error: {tmp_path / 'missing.mcap'}: no such file or " \
                                      "folder\n"


def test_help_text() -> None:
    out = CliRunner().invoke(command, ["--help"]).output
    assert "--json" in out and "Show what LOG holds" in out


def test_config_changes_topic_use(tmp_path: Path, mcap_log: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[topics]\nlaser = "/none"\nir = "/none2"\n')
    data = json.loads(run(str(mcap_log), "--json", "--config", str(cfg)))
    topics = {t["name"]: t["use"] for t in data["topics"]}
    assert topics["/laser/range"] == "Range ir (by radiation_type INFRARED)"


def test_no_predict_leaves_out_the_build_prediction(mcap_log: Path) -> None:
    full, bare = run(str(mcap_log)), run(str(mcap_log), "--no-predict")
    assert "the build will use" in full and "TF tree" in full
    assert "the build will use" not in bare and "TF tree" not in bare
    assert bare.splitlines()[:8] == full.splitlines()[:8]
    assert bare.splitlines()[-1] == "defects: none"
    assert "pose" in json.loads(run(str(mcap_log), "--json"))
    assert "pose" not in json.loads(run(str(mcap_log), "--json", "--no-predict"))
