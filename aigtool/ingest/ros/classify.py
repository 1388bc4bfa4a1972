"""What aigtool makes of a ROS topic: :func:`classify` (for `aigtool info`) and :func:`topic_role`.

The sensor kinds come from the registry (:mod:`aigtool.sensors`): a sensor_msgs/Range topic is
the kind whose topic key names it (``topics.laser``, ``topics.ir``), else the kind of its
radiation_type (INFRARED: ``ir``); a WrenchStamped topic is a foot, its leg from the topic
(``topics.foot_wrench`` with ``{leg}``) or else from the frame id ``{leg}_foot``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from aigtool.config import LEG_NAMES, Config
from aigtool.ingest.ros.names import (
    MAPPED_TYPES,
    MULTI_ECHO,
    POSE_TYPES,
    RANGE,
    WRENCH_STAMPED,
    norm_topic,
)
from aigtool.sensors import SENSORS, kinds_of

#: radiation_type values as sensor_msgs/Range names them.
RADIATION_NAMES = {0: "ULTRASOUND", 1: "INFRARED"}

# The Range kinds: those found by topic (in registry order), and by radiation_type.
_RANGE_BY_TOPIC = tuple(s for s in kinds_of(RANGE) if s.topic_key)
_RANGE_BY_RADIATION = {s.radiation: s.name for s in kinds_of(RANGE) if s.radiation is not None}
_FOOT_KIND = next(s for s in SENSORS if WRENCH_STAMPED in s.msgtypes)

ULTRASOUND_SKIP = ("ULTRASOUND Range on a topic that is neither "
                   + " nor ".join(s.topic_key for s in _RANGE_BY_TOPIC))
"""The skip reason of a Range of a radiation_type that no sensor kind reads off its topics."""


@dataclass(frozen=True)
class Usage:
    """What aigtool makes of one topic: the Record type and how, or why it ignores it."""

    record: str
    detail: str = ""
    reason: str = ""

    @property
    def text(self) -> str:
        """Return a short description: ``Range laser (by topic)``."""
        return f"{self.record} {self.detail}".strip() if self.record else ""


@dataclass(frozen=True)
class TopicRole:
    """What a topic decides about its messages.

    Attributes
    ----------
    leg : str or None
        The foot of a WrenchStamped topic named by ``topics.foot_wrench`` (None: from the
        frame id).
    sensor : str or None
        The sensor kind of a Range topic named by its topic key (None: from radiation_type).
    static : bool
        TF on ``topics.tf_static``.
    last_echo : bool
        A MultiEchoLaserScan gives the last echo of each beam (``sensors.scanner.echo``).
    """

    leg: str | None = None
    sensor: str | None = None
    static: bool = False
    last_echo: bool = False


def foot_topic_regex(cfg: Config) -> re.Pattern[str]:
    """Return the regex matching ``topics.foot_wrench`` with ``{leg}`` as group ``leg``."""
    pattern = norm_topic(_FOOT_KIND.topic(cfg))
    head, sep, tail = pattern.partition("{leg}")
    legs = "|".join(LEG_NAMES)
    if not sep:
        return re.compile(re.escape(pattern) + "$(?P<leg>)")
    return re.compile(re.escape(head) + f"(?P<leg>{legs})" + re.escape(tail) + "$")


_FOOT_FRAME = re.compile(r"^/?(?P<leg>" + "|".join(LEG_NAMES) + r")_foot$")


def range_kind_by_topic(topic: str, cfg: Config) -> str | None:
    """Return the sensor kind whose topic key names `topic` (normalised), or None."""
    for s in _RANGE_BY_TOPIC:
        if topic == norm_topic(s.topic(cfg)):
            return s.name
    return None


def classify(topic: str, msgtype: str, cfg: Config) -> Usage:
    """Return what aigtool makes of a topic of type `msgtype` (normalised) under `cfg`."""
    kind = MAPPED_TYPES.get(msgtype)
    if kind is None:
        return Usage("", reason=f"{msgtype or 'untyped'} is not a type aigtool maps")
    t = norm_topic(topic)
    if msgtype == WRENCH_STAMPED:
        m = foot_topic_regex(cfg).match(t)
        if m and m.group("leg"):
            return Usage(kind, f"{m.group('leg')} (by topic)")
        return Usage(kind, "(leg from frame_id '{leg}_foot')")
    if msgtype == RANGE:
        sensor = range_kind_by_topic(t, cfg)
        if sensor is not None:
            return Usage(kind, f"{sensor} (by topic)")
        by_radiation = ", ".join(f"{name} (by radiation_type {RADIATION_NAMES[r]})"
                                 for r, name in _RANGE_BY_RADIATION.items())
        return Usage(kind, by_radiation)
    if kind == "Transform":
        return Usage(kind, "(static)" if t == norm_topic(cfg.topics.tf_static) else "")
    if msgtype == MULTI_ECHO:
        return Usage(kind, f"({cfg.sensors.scanner.echo} echo)")
    if msgtype in POSE_TYPES:
        if t != norm_topic(cfg.topics.pose):
            return Usage("", reason=f"{msgtype.rsplit('/', 1)[-1]} on a topic other than "
                                    f"topics.pose ({cfg.topics.pose})")
        return Usage(kind, "(the body's pose)")
    return Usage(kind)


def topic_role(topic: str, msgtype: str, cfg: Config) -> TopicRole:
    """Return what `topic` (of normalised type `msgtype`) decides about its messages."""
    t = norm_topic(topic)
    leg: str | None = None
    sensor: str | None = None
    if msgtype == WRENCH_STAMPED:
        m = foot_topic_regex(cfg).match(t)
        leg = m.group("leg") if m and m.group("leg") else None
    elif msgtype == RANGE:
        sensor = range_kind_by_topic(t, cfg)
    return TopicRole(leg, sensor, t == norm_topic(cfg.topics.tf_static),
                     cfg.sensors.scanner.echo == "last")


def leg_from_frame(frame: str) -> str | None:
    """Return the leg of a foot frame id ``{leg}_foot``, or None."""
    m = _FOOT_FRAME.match(frame)
    return m.group("leg") if m else None


def bad_foot_frame(frame: str) -> str:
    """Return the skip reason of a WrenchStamped whose leg neither topic nor frame gives."""
    return f"frame_id {frame!r} is not '{{leg}}_foot' and the topic is not a foot topic"


def range_sensor(sensor: str | None, radiation: int) -> str | None:
    """Return the sensor kind of a Range: the topic's (`sensor`), else its radiation_type's."""
    if sensor is not None:
        return sensor
    return _RANGE_BY_RADIATION.get(radiation)
