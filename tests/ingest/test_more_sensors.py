"""More of the sensors users have: multi-echo scans by echo, pose topics, message range limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from aigtool.config import Config
from aigtool.ingest.records import LaserScan, Odometry
from aigtool.ingest.ros.classify import classify, topic_role
from aigtool.ingest.ros.fast import scan_decoder
from aigtool.ingest.ros.generic import record_from_object
from aigtool.ingest.ros.names import MULTI_ECHO, POSE_COV_STAMPED, POSE_STAMPED

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types


def header(frame: str) -> object:
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=2, nanosec=5),
                                    frame_id=frame)


def multi_echo() -> object:
    echo = T["sensor_msgs/msg/LaserEcho"]
    beams = [echo(np.array(e, dtype=np.float32)) for e in ([1.5, 2.0, 4.5], [], [3.0])]
    return T[MULTI_ECHO](header("/laser"), -1.0, 0.0, 0.5, 0.0, 0.0, 0.1, 10.0, beams,
                         [echo(np.zeros(0, dtype=np.float32))] * 3)


def last_echo_config() -> Config:
    cfg = Config()
    return dataclasses.replace(cfg, sensors=dataclasses.replace(
        cfg.sensors, scanner=dataclasses.replace(cfg.sensors.scanner, echo="last")))


@pytest.mark.parametrize("last", [False, True])
def test_multi_echo_gives_the_configured_echo_on_both_paths(last: bool) -> None:
    cfg = last_echo_config() if last else Config()
    role = topic_role("/multi", MULTI_ECHO, cfg)
    assert role.last_echo == last
    msg = multi_echo()
    slow = record_from_object(MULTI_ECHO, msg, "/multi", 0, last_echo=role.last_echo)[0]
    data = bytes(STORE.serialize_cdr(msg, MULTI_ECHO))
    fast = scan_decoder("/multi", True, True, role.last_echo)(data, 0)[0]
    want = [4.5 if last else 1.5, math.nan, 3.0]
    for rec in (slow, fast):
        assert isinstance(rec, LaserScan) and rec.frame_id == "laser"
        assert np.array_equal(rec.ranges_m, want, equal_nan=True)
        assert (rec.range_min_m, rec.range_max_m) == pytest.approx((0.1, 10.0))
    assert classify("/multi", MULTI_ECHO, cfg).text.endswith(
        "(last echo)" if last else "(first echo)")


@pytest.mark.parametrize("msgtype", [POSE_STAMPED, POSE_COV_STAMPED])
def test_a_pose_topic_is_the_body_pose_and_other_pose_topics_are_ignored(msgtype: str) -> None:
    cfg = Config()
    pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](1.0, 2.0, 3.0),
                                       T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.6, 0.8))
    if msgtype == POSE_STAMPED:
        msg = T[msgtype](header("/map"), pose)
    else:
        msg = T[msgtype](header("/map"), T["geometry_msgs/msg/PoseWithCovariance"](
            pose, np.zeros(36)))
    rec = record_from_object(msgtype, msg, "/pose", 0)[0]
    assert isinstance(rec, Odometry) and (rec.parent, rec.child) == ("map", "")
    assert rec.t_ns == 2_000_000_005
    assert np.array_equal(rec.position_m, [1.0, 2.0, 3.0])
    assert classify(cfg.topics.pose, msgtype, cfg).record == "Odometry"
    goal = classify("/move_base/goal", msgtype, cfg)
    assert goal.record == "" and "topics.pose" in goal.reason
