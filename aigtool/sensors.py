"""The sensor kinds a map is built from: one table, :data:`SENSORS`.

Each row is one kind of measurement the fuzzy update weighs by its quality:

=======  ====  =======================  ======================================  ==================
name     kind  quality key              ROS message types                       topic key
=======  ====  =======================  ======================================  ==================
laser    0     sensors.laser.quality    sensor_msgs/Range                       topics.laser
ir       1     sensors.ir.quality       sensor_msgs/Range (on another topic:    topics.ir
                                        radiation_type INFRARED)
foot     2     sensors.foot.quality     geometry_msgs/WrenchStamped             topics.foot_wrench
scanner  3     sensors.scanner.quality  sensor_msgs/LaserScan,                  (any topic)
                                        MultiEchoLaserScan, PointCloud2
=======  ====  =======================  ======================================  ==================

The kind number is the bit of a cell's sensor mask (``mask |= 1 << kind``) and the index of the
kind's quality in a gain table. Ingest classifies a ROS topic with the message types and topic
keys of this table, the pipeline counts and weighs each kind by its row, and `aigtool info`
names the kinds from it. Adding a sensor kind means one row here plus its decoder
(docs/formats.md, "Sensor kinds").

This module imports nothing of aigtool: every layer may read it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: ROS message types (ROS 2 spelling) the kinds are read from.
RANGE = "sensor_msgs/msg/Range"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
MULTI_ECHO = "sensor_msgs/msg/MultiEchoLaserScan"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"

#: sensor_msgs/Range radiation_type values.
RADIATION_ULTRASOUND = 0
RADIATION_INFRARED = 1


@dataclass(frozen=True)
class SensorKind:
    """One kind of sensor: its name, kind number, quality key and message types.

    Attributes
    ----------
    name : str
        The name records, counts and reports use (``Range.sensor``, ``summary.json``).
    kind : int
        Kind number: the bit of the cell sensor mask, the index of the quality in a gain table.
    quality_key : str
        Dotted configuration key of the quality the fuzzy rules see.
    msgtypes : tuple of str
        ROS message types (ROS 2 spelling) whose topics are classified as this kind.
    topic_key : str
        Dotted configuration key of the topic that is this kind ("" if any topic of its types
        is; ``{leg}`` in the topic stands for the leg).
    radiation : int or None
        A sensor_msgs/Range on a topic of no kind's `topic_key` is this kind when its
        radiation_type is this value.
    label : str
        How text output names the kind (``IR``).
    """

    name: str
    kind: int
    quality_key: str
    msgtypes: tuple[str, ...]
    topic_key: str = ""
    radiation: int | None = None
    label: str = ""

    @property
    def bit(self) -> int:
        """Return the kind's bit of the sensor mask, ``1 << kind``."""
        return 1 << self.kind

    def quality(self, cfg: Any) -> float:
        """Return the kind's quality in `cfg` (a :class:`aigtool.config.Config`)."""
        return float(config_value(cfg, self.quality_key))

    def topic(self, cfg: Any) -> str:
        """Return the kind's topic in `cfg` as configured ("" if it has no topic key)."""
        return str(config_value(cfg, self.topic_key)) if self.topic_key else ""


SENSORS: tuple[SensorKind, ...] = (
    SensorKind("laser", 0, "sensors.laser.quality", (RANGE,), "topics.laser", label="laser"),
    SensorKind("ir", 1, "sensors.ir.quality", (RANGE,), "topics.ir",
               radiation=RADIATION_INFRARED, label="IR"),
    SensorKind("foot", 2, "sensors.foot.quality", (WRENCH_STAMPED,), "topics.foot_wrench",
               label="foot"),
    SensorKind("scanner", 3, "sensors.scanner.quality", (LASER_SCAN, MULTI_ECHO, POINT_CLOUD2),
               label="scanner"),
)
"""The sensor kinds, in kind order (``SENSORS[k].kind == k``)."""

N_SENSOR_KINDS = len(SENSORS)

#: Kind by name.
BY_NAME: dict[str, SensorKind] = {s.name: s for s in SENSORS}

LASER, IR, FOOT, SCANNER = (BY_NAME[n].kind for n in ("laser", "ir", "foot", "scanner"))
"""The kind numbers of the four kinds, for code that handles one of them."""


def config_value(cfg: Any, key: str) -> Any:
    """Return the value at dotted `key` of a configuration object (``sensors.ir.quality``).

    Examples
    --------
    >>> from aigtool.config import Config
    >>> config_value(Config(), "topics.laser")
    '/laser/range'
    """
    value = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def qualities(cfg: Any) -> list[float]:
    """Return the quality of every kind in `cfg`, in kind order (what a gain table takes).

    Examples
    --------
    >>> from aigtool.config import Config
    >>> qualities(Config())
    [0.8, 0.5, 0.95, 0.7]
    """
    return [s.quality(cfg) for s in SENSORS]


def kinds_of(msgtype: str) -> tuple[SensorKind, ...]:
    """Return the kinds whose topics of message type `msgtype` may be (ROS 2 spelling)."""
    return tuple(s for s in SENSORS if msgtype in s.msgtypes)


def names() -> tuple[str, ...]:
    """Return the kinds' names in kind order."""
    return tuple(s.name for s in SENSORS)


def range_kind_of_radiation(radiation: int) -> SensorKind | None:
    """Return the kind a sensor_msgs/Range of `radiation` type is off its topics, or None."""
    for s in SENSORS:
        if RANGE in s.msgtypes and s.radiation is not None and s.radiation == radiation:
            return s
    return None
