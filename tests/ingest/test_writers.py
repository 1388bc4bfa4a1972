"""Log writers: every format read back by the reference libraries and by aigtool, bytes stable."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from synthetic import synthetic_records

from aigtool.config import Config
from aigtool.errors import OutputError
from aigtool.ingest.detect import open_log
from aigtool.ingest.records import Record, ScanRequest, Transform
from aigtool.ingest.ros.classify import classify
from aigtool.ingest.ros.generic import record_from_object
from aigtool.ingest.ros.names import IMU, normalize_msgtype
from aigtool.ingest.writers import FORMATS, write_log

SECONDS = 2.0


@pytest.fixture(scope="module")
def records() -> list[Record]:
    return synthetic_records(SECONDS)


@pytest.fixture(scope="module")
def written(records: list[Record], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("written")
    names = {"mcap": "log.mcap", "ros2": "log_ros2", "ros1": "log.bag", "serial": "log.serial"}
    return {fmt: write_log(records, d / names[fmt], fmt, cfg=Config()) for fmt in FORMATS}


def key(rec: Any) -> tuple[Any, ...]:
    """A comparable form of a record, without its source (topic names differ by format)."""
    out: list[Any] = [type(rec).__name__]
    for f in dataclasses.fields(rec):
        if f.name == "source":
            continue
        v = getattr(rec, f.name)
        if isinstance(v, np.ndarray):
            out.append(tuple("nan" if isinstance(x, float) and math.isnan(x) else x
                             for x in np.asarray(v, dtype=np.float64).ravel().tolist()))
        else:
            out.append(v)
    return tuple(out)


def ros_expected(records: list[Record]) -> list[tuple[Any, ...]]:
    return sorted(key(r) for r in records if not isinstance(r, ScanRequest))


def from_objects(items: list[tuple[str, str, int, Any]], cfg: Config) -> list[tuple[Any, ...]]:
    """Records of (topic, type, log time, decoded message object), as aigtool maps them."""
    out: list[tuple[Any, ...]] = []
    for topic, msgtype, t, msg in items:
        u = classify(topic, normalize_msgtype(msgtype), cfg)
        leg = u.detail.split()[0] if msgtype.endswith("WrenchStamped") else None
        sensor = u.detail.split()[0] if msgtype.endswith("Range") else None
        recs = record_from_object(normalize_msgtype(msgtype), msg, topic, t, leg=leg,
                                     sensor=sensor, static=topic == cfg.topics.tf_static)
        assert not isinstance(recs, str), (topic, recs)
        out.extend(key(r) for r in recs)
    return sorted(out)


def test_mcap_reads_back_with_mcap_and_mcap_ros2(records: list[Record],
                                                  written: dict[str, Path]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(written["mcap"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {
            "zstd"}
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        header = reader.get_header()
        assert header.profile == "ros2" and header.library.startswith("aigtool ")
        schemas = {s.name: s for s in summary.schemas.values()}
        assert {s.encoding for s in schemas.values()} == {"ros2msg"}
        imu = schemas[IMU].data.decode()
        assert "MSG: std_msgs/Header" in imu and "MSG: geometry_msgs/Quaternion" in imu
        chans = {c.topic: c for c in summary.channels.values()}
        assert "transient_local" in chans["/tf_static"].metadata["offered_qos_profiles"]
        items = [(c.topic, s.name if s else "", m.log_time, d) for s, c, m, d in
                 reader.iter_decoded_messages()]
    assert from_objects(items, Config()) == ros_expected(records)
    times = [t for _, _, t, _ in items]
    assert times == sorted(times)


def test_ros2_reads_back_with_rosbags(records: list[Record], written: dict[str, Path]) -> None:
    from rosbags.highlevel import AnyReader
    from ruamel.yaml import YAML

    meta = YAML(typ="safe", pure=True).load((written["ros2"] / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"]) == (9, "mcap")
    assert info["relative_file_paths"] == ["log_ros2.mcap"]
    with AnyReader([written["ros2"]]) as r:
        items = [(c.topic, c.msgtype, t, r.deserialize(d, c.msgtype))
                 for c, t, d in r.messages()]
        qos = {c.topic: getattr(c.ext, "offered_qos_profiles", None) for c in r.connections}
    assert from_objects(items, Config()) == ros_expected(records)
    static_qos = qos["/tf_static"]
    assert static_qos is not None and static_qos[0].durability.name == "TRANSIENT_LOCAL"


def test_ros1_reads_back_with_rosbags(records: list[Record], written: dict[str, Path]) -> None:
    from rosbags.highlevel import AnyReader

    with AnyReader([written["ros1"]]) as r:
        items = [(c.topic, c.msgtype, t, r.deserialize(d, c.msgtype))
                 for c, t, d in r.messages()]
        latched = {c.topic: getattr(c.ext, "latching", None) for c in r.connections}
    assert from_objects(items, Config()) == ros_expected(records)
    assert latched["/tf_static"] == 1 and latched["/imu/data"] is None


def test_serial_reads_back_with_the_serial_codec(records: list[Record],
                                                 written: dict[str, Path]) -> None:
    from aigtool.ingest.serial import decode_bytes, quantize_records

    back, stats = decode_bytes(written["serial"].read_bytes(), "log.serial")
    assert stats.bytes_skipped == 0 and stats.crc_errors == 0
    carried = [r for r in records if not isinstance(r, Transform)
               and type(r).__name__ not in ("Odometry", "LaserScan", "PointCloud")]
    assert [key(r) for r in back] == [key(r) for r in quantize_records(carried)]


@pytest.mark.parametrize("fmt", ["mcap", "ros2", "ros1"])
def test_aigtool_reads_back_every_ros_format(records: list[Record], written: dict[str, Path],
                                             fmt: str) -> None:
    with open_log(written[fmt]) as log:
        back = list(log.records())
        assert log.defects.time_backwards == 0 and log.defects.notes == []
        assert (log.start_ns, log.end_ns) == (records[0].t_ns, records[-1].t_ns)
    assert sorted(key(r) for r in back) == ros_expected(records)
    # Log-time order, and within one time the order the records were written in.
    assert [key(r) for r in back] == [key(r) for r in records if not isinstance(r, ScanRequest)]


@pytest.mark.parametrize("fmt", FORMATS)
def test_two_writes_give_the_same_bytes(records: list[Record], written: dict[str, Path],
                                        tmp_path: Path, fmt: str) -> None:
    again = write_log(records, tmp_path / written[fmt].name, fmt, cfg=Config())

    def files(p: Path) -> dict[str, bytes]:
        if p.is_dir():
            return {q.name: q.read_bytes() for q in sorted(p.iterdir())}
        return {"": p.read_bytes()}

    assert files(again) == files(written[fmt])


def test_out_of_order_input_is_written_in_time_order(records: list[Record],
                                                     tmp_path: Path) -> None:
    shuffled = list(reversed(records[:300]))
    p = write_log(shuffled, tmp_path / "x.mcap", "mcap", cfg=Config())
    with open_log(p) as log:
        times = [t for _, t in log.message_times()]
    assert times == sorted(times)


def test_topics_follow_the_config(tmp_path: Path) -> None:
    cfg = Config()
    cfg.topics.foot_wrench = "/lauron/{leg}/force"
    cfg.topics.laser = "/head/laser"
    p = write_log(synthetic_records(0.1), tmp_path / "x.mcap", "mcap", cfg=cfg)
    with open_log(p, cfg=cfg) as log:
        topics = {t.name: t.use for t in log.topics}
    assert topics["/lauron/LF/force"] == "FootForce LF (by topic)"
    assert topics["/head/laser"] == "Range laser (by topic)"


def test_refuses_to_overwrite(written: dict[str, Path]) -> None:
    for fmt, p in written.items():
        with pytest.raises(OutputError, match="exists already; not overwriting"):
            write_log([], p, fmt, cfg=Config())


@pytest.mark.parametrize(("fmt", "compression", "match"), [
    ("tar", None, "unknown format 'tar'"),
    ("mcap", "lz4", "compression 'lz4' is not an option of format 'mcap'"),
    ("ros1", "zip", "compression 'zip' is not an option"),
])
def test_bad_arguments(tmp_path: Path, fmt: str, compression: str | None, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_log([], tmp_path / "x", fmt, cfg=Config(), compression=compression)


def test_nothing_partial_is_left_behind(tmp_path: Path) -> None:
    # The serial line carries FootForce only as six legs of one time: this cannot be sent.
    from aigtool.ingest.records import FootForce

    bad = [FootForce(1, "LF", np.zeros(3))]
    with pytest.raises(ValueError, match="six FootForce"):
        write_log(bad, tmp_path / "x.serial", "serial", cfg=Config())
    assert not (tmp_path / "x.serial").exists()
    with pytest.raises(ValueError, match="outside the time range"):
        write_log([FootForce(2**40 * 10**9, "LF", np.zeros(3))], tmp_path / "b", "ros2",
                  cfg=Config())
    assert not (tmp_path / "b").exists()


def test_empty_logs(tmp_path: Path) -> None:
    for fmt in FORMATS:
        p = write_log([], tmp_path / f"e_{fmt}", fmt, cfg=Config())
        assert p.exists()
        if fmt != "serial":
            with open_log(p) as log:
                assert log.message_count == 0 and list(log.records()) == []
