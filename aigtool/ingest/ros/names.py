"""ROS message type names and the spelling rules of types, topics and frame ids.

The message types aigtool maps (:data:`MAPPED_TYPES`) in the ROS 2 spelling ``pkg/msg/Type``;
those a sensor kind is read from come from the sensor registry (:mod:`aigtool.sensors`).
"""

from __future__ import annotations

from aigtool.sensors import LASER_SCAN, MULTI_ECHO, POINT_CLOUD2, RANGE, WRENCH_STAMPED

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF1_MESSAGE = "tf/msg/tfMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_TYPES = (POSE_STAMPED, POSE_COV_STAMPED)
"""Pose messages without a child frame: on ``topics.pose`` they are the body's pose."""

#: message type -> Record type it maps to
MAPPED_TYPES: dict[str, str] = {
    JOINT_STATE: "JointState", WRENCH_STAMPED: "FootForce", RANGE: "Range", IMU: "Imu",
    TF_MESSAGE: "Transform", TF1_MESSAGE: "Transform", ODOMETRY: "Odometry",
    LASER_SCAN: "LaserScan", MULTI_ECHO: "LaserScan", POINT_CLOUD2: "PointCloud",
    POSE_STAMPED: "Odometry", POSE_COV_STAMPED: "Odometry",
}

#: types with hand-written decoders (the high-rate sensors, and the types whose generic
#: decoding is slow: TF at body-pose rate, odometry, and scans with one object per beam)
FAST_TYPES = frozenset({JOINT_STATE, WRENCH_STAMPED, RANGE, IMU, TF_MESSAGE, TF1_MESSAGE,
                        ODOMETRY, LASER_SCAN, MULTI_ECHO})

# tf/tfMessage (ROS 1) has the layout of tf2_msgs/TFMessage.
LAYOUT_ALIASES = {TF1_MESSAGE: TF_MESSAGE}
TF_TYPES = (TF_MESSAGE, TF1_MESSAGE)
"""The two names of the TF message (ROS 2 tf2_msgs, ROS 1 tf)."""

__all__ = ["FAST_TYPES", "IMU", "JOINT_STATE", "LASER_SCAN", "LAYOUT_ALIASES", "MAPPED_TYPES",
           "MULTI_ECHO", "ODOMETRY", "POINT_CLOUD2", "POSE_COV_STAMPED", "POSE_STAMPED",
           "POSE_TYPES", "RANGE", "TF1_MESSAGE", "TF_MESSAGE",
           "TF_TYPES", "WRENCH_STAMPED", "norm_frame", "norm_topic", "normalize_msgtype",
           "ros1_msgtype"]


def normalize_msgtype(name: str) -> str:
    """Return a message type name in the ROS 2 spelling ``pkg/msg/Type``.

    ROS 1 names (``sensor_msgs/Imu``) get the ``msg`` part; ROS 2 names pass unchanged.
    """
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def ros1_msgtype(name: str) -> str:
    """Return a normalised type name in the ROS 1 spelling ``pkg/Type``."""
    parts = name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return name


def norm_topic(topic: str) -> str:
    """Return a topic with exactly one leading ``/`` (ROS 1 logs may have none)."""
    return "/" + topic.lstrip("/")


def norm_frame(frame_id: str) -> str:
    """Return a frame id without the leading ``/`` that old ROS 1 frames carry."""
    return frame_id[1:] if frame_id.startswith("/") else frame_id

