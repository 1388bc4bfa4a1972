"""The sensor registry (aigtool.sensors): one table that every stage reads."""

from __future__ import annotations

from pathlib import Path

import pytest

from aigtool import sensors
from aigtool.config import Config, load_config
from aigtool.errors import ConfigError
from aigtool.grid import fuzzy
from aigtool.ingest.ros.classify import classify, range_sensor, topic_role
from aigtool.ingest.ros.encode import range_topic
from aigtool.ingest.ros.names import MAPPED_TYPES
from aigtool.sensors import BY_NAME, SENSORS


def test_kind_numbers_are_the_grids_sensor_constants() -> None:
    # grid/ keeps its own SENSOR_* until it reads the registry; they must agree.
    assert [s.kind for s in SENSORS] == list(range(len(SENSORS)))
    assert (fuzzy.SENSOR_LASER, fuzzy.SENSOR_IR, fuzzy.SENSOR_FOOT, fuzzy.SENSOR_SCANNER) == (
        BY_NAME["laser"].kind, BY_NAME["ir"].kind, BY_NAME["foot"].kind,
        BY_NAME["scanner"].kind)
    assert (sensors.LASER, sensors.IR, sensors.FOOT, sensors.SCANNER) == (0, 1, 2, 3)
    assert fuzzy.N_SENSOR_KINDS == sensors.N_SENSOR_KINDS
    assert [s.bit for s in SENSORS] == [1, 2, 4, 8]


def test_qualities_come_from_the_config_keys_in_kind_order() -> None:
    cfg = Config()
    s = cfg.sensors
    assert sensors.qualities(cfg) == [s.laser.quality, s.ir.quality, s.foot.quality,
                                      s.scanner.quality]
    cfg.sensors.ir.quality = 0.25
    assert BY_NAME["ir"].quality(cfg) == 0.25
    assert sensors.names() == ("laser", "ir", "foot", "scanner")


def test_the_pipeline_names_its_counts_after_the_registry() -> None:
    from aigtool.pipeline import SENSOR_NAMES

    assert SENSOR_NAMES == {s.kind: s.name for s in SENSORS}


def test_every_kind_reads_mapped_types_and_configured_topics() -> None:
    cfg = Config()
    for s in SENSORS:
        assert s.msgtypes and all(t in MAPPED_TYPES for t in s.msgtypes), s.name
        if s.topic_key:
            assert isinstance(s.topic(cfg), str) and s.topic(cfg).startswith("/")
    assert sensors.kinds_of(sensors.RANGE) == (BY_NAME["laser"], BY_NAME["ir"])
    assert sensors.kinds_of("sensor_msgs/msg/Imu") == ()


def test_range_topics_are_classified_by_the_registry() -> None:
    cfg = Config()
    for s in sensors.kinds_of(sensors.RANGE):
        assert classify(s.topic(cfg), sensors.RANGE, cfg).text == f"Range {s.name} (by topic)"
        assert topic_role(s.topic(cfg), sensors.RANGE, cfg).sensor == s.name
        assert range_topic(s.name, cfg) == s.topic(cfg)
    other = classify("/some/range", sensors.RANGE, cfg)
    assert other.text == "Range ir (by radiation_type INFRARED)"
    assert range_sensor(None, sensors.RADIATION_INFRARED) == "ir"
    assert range_sensor(None, sensors.RADIATION_ULTRASOUND) is None
    assert range_sensor("laser", sensors.RADIATION_INFRARED) == "laser"
    cfg.topics.ir = "/head/ir"
    assert topic_role("/head/ir", sensors.RANGE, cfg).sensor == "ir"
    with pytest.raises(ValueError, match="sonar"):
        range_topic("sonar", cfg)


def test_config_checks_the_range_of_every_range_kind(tmp_path: Path) -> None:
    for name in ("laser", "ir", "scanner"):
        p = tmp_path / f"{name}.toml"
        p.write_text(f"[sensors.{name}]\nmin_range_m = 9.0\nmax_range_m = 1.0\n")
        with pytest.raises(ConfigError, match=rf"sensors\.{name}\.min_range_m"):
            load_config(p)
