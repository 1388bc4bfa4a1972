"""Records from messages as rosbags deserialises them: the path of every non-standard type.

PointCloud2, big-endian CDR and definitions other than the standard ones are deserialised by
rosbags' generated code (a typestore from :mod:`aigtool.ingest.ros.typestore`);
:func:`record_from_object` maps the message objects to records, as the hand-written decoders
of :mod:`aigtool.ingest.ros.fast` do from bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    LaserScan,
    Odometry,
    PointCloud,
    Range,
    Record,
    Transform,
)
from aigtool.ingest.ros.classify import (
    ULTRASOUND_SKIP,
    bad_foot_frame,
    leg_from_frame,
    range_sensor,
)
from aigtool.ingest.ros.names import (
    IMU,
    JOINT_STATE,
    LASER_SCAN,
    MULTI_ECHO,
    ODOMETRY,
    POINT_CLOUD2,
    POSE_TYPES,
    RANGE,
    TF_TYPES,
    WRENCH_STAMPED,
    norm_frame,
)
from aigtool.ingest.ros.wire import NS, DecodeError


def _obj_stamp(header: Any, log_ns: int) -> int:
    t = int(header.stamp.sec) * NS + int(header.stamp.nanosec)
    return t or log_ns


def _vec3(v: Any) -> NDArray[np.float64]:
    return np.array((v.x, v.y, v.z), dtype=np.float64)


def _quat(q: Any) -> NDArray[np.float64]:
    return np.array((q.x, q.y, q.z, q.w), dtype=np.float64)


POINTFIELD_DTYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4",
                                     7: "f4", 8: "f8"}


def cloud_points(fields: Sequence[tuple[str, int, int, int]], is_bigendian: bool,
                 point_step: int, row_step: int, height: int, width: int,
                 data: bytes | NDArray[np.uint8]) -> NDArray[np.float64]:
    """Return the x, y, z of a PointCloud2's points as float64, dropping non-finite points.

    Parameters
    ----------
    fields : sequence of (name, offset, datatype, count)
        The PointField entries; x, y and z must be present, of any PointField datatype.
    is_bigendian, point_step, row_step, height, width, data
        As in sensor_msgs/PointCloud2; rows may be padded (row_step > width * point_step).

    Returns
    -------
    ndarray, shape (N, 3), float64
        Points in the cloud's frame, metres.
    """
    by_name = {f[0]: f for f in fields}
    missing = [n for n in "xyz" if n not in by_name]
    if missing:
        raise DecodeError(f"PointCloud2 has no {'/'.join(missing)} field")
    order = ">" if is_bigendian else "<"
    names, formats, offsets = [], [], []
    for n in "xyz":
        _, off, dt, _count = by_name[n]
        code = POINTFIELD_DTYPES.get(int(dt))
        if code is None:
            raise DecodeError(f"PointCloud2 field {n} has unknown datatype {dt}")
        if off + np.dtype(code).itemsize > point_step:
            raise DecodeError(f"PointCloud2 field {n} at offset {off} exceeds point_step "
                              f"{point_step}")
        names.append(n)
        formats.append(order + code)
        offsets.append(int(off))
    n_points = height * width
    if n_points == 0:
        return np.zeros((0, 3), dtype=np.float64)
    raw = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else np.asarray(data)
    need = (height - 1) * row_step + width * point_step
    if row_step < width * point_step or raw.size < need:
        raise DecodeError(f"PointCloud2 data holds {raw.size} bytes, {height} x {width} points "
                          f"of {point_step} bytes (row_step {row_step}) need {need}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                      "itemsize": point_step})
    rows = np.ndarray((height, width), dtype=dtype, buffer=raw.data, strides=(row_step,
                                                                              point_step))
    pts = np.empty((n_points, 3), dtype=np.float64)
    flat = rows.reshape(-1)
    for i, n in enumerate(names):
        pts[:, i] = flat[n]
    keep = np.isfinite(pts).all(axis=1)
    return pts if keep.all() else pts[keep]


def record_from_object(msgtype: str, msg: Any, topic: str, log_ns: int, *,
                       leg: str | None = None, sensor: str | None = None,
                       static: bool = False, last_echo: bool = False) -> Sequence[Record] | str:
    """Return the records of one deserialised rosbags message, or the reason it is skipped.

    Parameters
    ----------
    msgtype : str
        Normalised type name (one of :data:`MAPPED_TYPES`).
    msg : object
        The message as rosbags deserialises it.
    topic : str
        The topic, stored as the records' ``source``.
    log_ns : int
        Log time, used when the header stamp is zero.
    leg, sensor, static, last_echo
        What the topic decides (see :func:`classify`): the foot of a WrenchStamped topic, the
        sensor of a Range topic, whether TF is static, which echo of a MultiEchoLaserScan.
    """
    if msgtype == JOINT_STATE:
        names = tuple(str(n) for n in msg.name)
        position = np.asarray(msg.position, dtype=np.float64)
        if position.size == 0:
            return "no joint positions"
        k = min(len(names), position.size)
        return (JointState(_obj_stamp(msg.header, log_ns), names[:k], position[:k].copy(),
                           topic),)
    if msgtype == WRENCH_STAMPED:
        the_leg = leg if leg is not None else leg_from_frame(msg.header.frame_id)
        if the_leg is None:
            return bad_foot_frame(msg.header.frame_id)
        return (FootForce(_obj_stamp(msg.header, log_ns), the_leg, _vec3(msg.wrench.force),
                          topic),)
    if msgtype == RANGE:
        kind = range_sensor(sensor, int(msg.radiation_type))
        if kind is None:
            return ULTRASOUND_SKIP
        return (Range(_obj_stamp(msg.header, log_ns), kind, norm_frame(msg.header.frame_id),
                      float(msg.range), float(msg.min_range), float(msg.max_range),
                      float(msg.field_of_view), topic),)
    if msgtype == IMU:
        cov = msg.orientation_covariance
        orientation = None if float(cov[0]) == -1.0 else _quat(msg.orientation)
        return (Imu(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                    orientation, _vec3(msg.angular_velocity), _vec3(msg.linear_acceleration),
                    topic),)
    if msgtype in TF_TYPES:
        out: list[Record] = []
        for tf in msg.transforms:
            tr = tf.transform
            out.append(Transform(_obj_stamp(tf.header, log_ns), norm_frame(tf.header.frame_id),
                                 norm_frame(tf.child_frame_id), _vec3(tr.translation),
                                 _quat(tr.rotation), static, topic))
        return out if out else "TFMessage without transforms"
    if msgtype == ODOMETRY:
        pose = msg.pose.pose
        return (Odometry(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                         norm_frame(msg.child_frame_id), _vec3(pose.position),
                         _quat(pose.orientation), topic),)
    if msgtype in POSE_TYPES:
        # no child frame: the body's pose in header.frame_id (docs/frames.md)
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
        return (Odometry(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id), "",
                         _vec3(pose.position), _quat(pose.orientation), topic),)
    if msgtype == LASER_SCAN:
        return (LaserScan(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                          float(msg.angle_min), float(msg.angle_increment),
                          float(msg.range_min), float(msg.range_max),
                          np.asarray(msg.ranges, dtype=np.float64).copy(), topic),)
    if msgtype == MULTI_ECHO:
        k = -1 if last_echo else 0
        echo = np.array([e.echoes[k] if len(e.echoes) else math.nan for e in msg.ranges],
                        dtype=np.float64)
        return (LaserScan(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                          float(msg.angle_min), float(msg.angle_increment),
                          float(msg.range_min), float(msg.range_max), echo, topic),)
    if msgtype == POINT_CLOUD2:
        fields = [(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
        pts = cloud_points(fields, bool(msg.is_bigendian), int(msg.point_step),
                           int(msg.row_step), int(msg.height), int(msg.width), msg.data)
        return (PointCloud(_obj_stamp(msg.header, log_ns), norm_frame(msg.header.frame_id),
                           pts, topic),)
    return f"{msgtype} is not a type aigtool maps"
