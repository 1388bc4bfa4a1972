"""Small logs of robots that are not LAURON, made in code: an analytic scene seen through TF.

The scene (world frame, z up): a floor at ``z = FLOOR_Z`` and a box on it, ``BOX`` (x0, x1,
y0, y1) high ``BOX_H``. Every reading is the true range from the sensor's true pose at the
reading's stamp (the transforms evaluated analytically, not interpolated), so a map built from
the log must show the floor and the box where they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool.ingest.records import LaserScan, Odometry, PointCloud, Record, Transform
from aigtool.robot.transforms import (
    invert_pose,
    matrix_to_quat_xyzw,
    pose_from_rpy,
    transform_points,
    transform_vectors,
)

F64 = NDArray[np.float64]

FLOOR_Z = 0.0
BOX = (1.4, 2.0, -0.4, 0.4)
BOX_H = 0.30
T0_NS = 1_000_000_000
MAX_RANGE_M = 6.0


def height_at(x: F64, y: F64) -> F64:
    """Return the scene's surface height at world (x, y)."""
    x0, x1, y0, y1 = BOX
    inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return np.where(inside, FLOOR_Z + BOX_H, FLOOR_Z)


def cast(origin: F64, dirs: F64) -> F64:
    """Return the range along each unit direction (N, 3) from `origin` to the scene (inf: none)."""
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 2] < -1e-9, (FLOOR_Z - o[2]) / d[:, 2], np.inf)
        lo = np.array([BOX[0], BOX[2], FLOOR_Z])
        hi = np.array([BOX[1], BOX[3], FLOOR_Z + BOX_H])
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit_box = (tmax >= np.maximum(tmin, 0.0)) & (tmin > 0)
    t_box = np.where(hit_box, tmin, np.inf)
    t = np.minimum(t_floor, t_box)
    return np.where(t <= MAX_RANGE_M, t, np.inf)


def tf(t_ns: int, parent: str, child: str, pose: F64, static: bool = False) -> Transform:
    """Return the Transform record parent <- child of a 4x4 pose."""
    return Transform(t_ns, parent, child, pose[:3, 3].copy(), matrix_to_quat_xyzw(pose[:3, :3]),
                     static)


def scan_dirs(n: int = 61, half_rad: float = 0.8) -> tuple[float, float, F64]:
    """Return angle_min, angle_increment and the beam directions (n, 3) of a 2D scanner."""
    a = np.linspace(-half_rad, half_rad, n)
    return -half_rad, 2 * half_rad / (n - 1), np.stack([np.cos(a), np.sin(a), np.zeros(n)], 1)


def scan_at(t_ns: int, frame: str, world_from_sensor: F64) -> LaserScan:
    """Return the LaserScan a 2D scanner at `world_from_sensor` reads of the scene."""
    amin, ainc, dirs = scan_dirs()
    r = cast(world_from_sensor[:3, 3], transform_vectors(world_from_sensor, dirs))
    r = np.where(np.isfinite(r), r, np.inf)
    return LaserScan(t_ns, frame, amin, ainc, 0.05, MAX_RANGE_M, r.astype(np.float32)
                     .astype(np.float64))


def cloud_at(t_ns: int, frame: str, world_from_optical: F64, h: int = 16, w: int = 24
             ) -> PointCloud:
    """Return a depth camera's cloud (optical frame: z forward, x right, y down), NaN misses."""
    u = np.linspace(-0.5, 0.5, w)
    v = np.linspace(-0.35, 0.35, h)
    uu, vv = np.meshgrid(u, v)
    d = np.stack([np.tan(uu), np.tan(vv), np.ones_like(uu)], -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = cast(world_from_optical[:3, 3], transform_vectors(world_from_optical, d))
    pts = d * r[:, None]
    pts[~np.isfinite(r)] = np.nan
    return PointCloud(t_ns, frame, pts)


def tilt(t_s: float) -> float:
    """Return the pitch of the tilting unit's joint at time `t_s` (radians, down is positive)."""
    return 0.55 + 0.25 * math.sin(2 * math.pi * 0.4 * t_s)


@dataclass
class Scene:
    """A log's records and what the tests expect of its build."""

    records: list[Record]
    config: dict[str, dict[str, object]] = field(default_factory=dict)
    gap_scans: int = 0  # scans whose stamp falls in a TF gap
    beams: int = 61


def _tilting(duration_s: float = 4.0, *, names: dict[str, str] | None = None,
             gap: tuple[float, float] | None = None) -> tuple[list[Record], int]:
    """Return a tilting 2D scanner: unit_base -> tilt_link (moving, 40 Hz) -> laser (static)."""
    n = names or {}
    base, joint, laser = (n.get(k, k) for k in ("unit_base", "tilt_link", "laser"))
    height = 1.0  # the joint is 1 m above the floor, which is the world (unit_base) z = 0
    mount = pose_from_rpy([0.05, 0.0, 0.0], [0.0, 0.0, 0.0])
    recs: list[Record] = [tf(T0_NS, joint, laser, mount, static=True)]
    for k in range(int(duration_s * 40) + 1):
        t = k * 0.025
        if gap is not None and gap[0] < t < gap[1]:
            continue
        recs.append(tf(T0_NS + k * 25_000_000, base, joint,
                       pose_from_rpy([0.0, 0.0, height], [0.0, tilt(t), 0.0])))
    gap_scans = 0
    for k in range(int(duration_s * 20)):
        t = 0.0125 + k * 0.05  # between two TF samples
        if gap is not None and gap[0] < t < gap[1]:
            gap_scans += 1
        world_laser = pose_from_rpy([0.0, 0.0, height], [0.0, tilt(t), 0.0]) @ mount
        recs.append(scan_at(T0_NS + int(round(t * 1e9)), laser, world_laser))
    return sorted(recs, key=lambda r: r.t_ns), gap_scans


def tilting_unit() -> Scene:
    """A tilting laser unit with no odom: world unit_base, body the moving tilt joint."""
    recs, _ = _tilting()
    return Scene(recs, {"pose": {"world_frame": "unit_base", "body_frame": "tilt_link"}},
                 beams=61)


def slash_frames() -> Scene:
    """The tilting unit with ROS 1 frame names, and the config's written with a slash too."""
    recs, _ = _tilting(names={"unit_base": "/unit_base", "tilt_link": "/tilt_link",
                              "laser": "/laser"})
    return Scene(recs, {"pose": {"world_frame": "/unit_base", "body_frame": "/laser"}})


def prefixed_frames() -> Scene:
    """The tilting unit under a tf_prefix ``robot1``."""
    recs, _ = _tilting(names={"unit_base": "robot1/unit_base", "tilt_link": "robot1/tilt_link",
                              "laser": "/robot1/laser"})
    return Scene(recs, {"pose": {"tf_prefix": "robot1", "world_frame": "unit_base",
                                 "body_frame": "unit_base"}})


def tf_gap() -> Scene:
    """The tilting unit whose TF is silent for 1 s: the scans in the gap must be dropped."""
    recs, gap_scans = _tilting(gap=(1.5, 2.5))
    return Scene(recs, {"pose": {"world_frame": "unit_base", "body_frame": "unit_base"}},
                 gap_scans=gap_scans)


def fixed_sensor() -> Scene:
    """A scanner on a fixed base: world = body, one static mount, pitched down."""
    mount = pose_from_rpy([0.0, 0.0, 0.7], [0.0, 0.25, 0.0])
    recs: list[Record] = [tf(T0_NS, "post", "laser", mount, static=True)]
    for k in range(20):
        recs.append(scan_at(T0_NS + 1_000_000 + k * 50_000_000, "laser", mount))
    return Scene(recs, {"pose": {"world_frame": "post", "body_frame": "post"}})


def _driving(t: float) -> F64:
    """Return odom <- base_link of a platform driving along x at 0.2 m/s, 0.5 m above the floor."""
    return pose_from_rpy([0.2 * t, 0.02 * t, 0.5], [0.0, 0.0, 0.05 * t])


LASER_ON_BASE = pose_from_rpy([0.2, 0.0, 0.1], [0.0, 0.45, 0.0])
CAMERA_ON_BASE = pose_from_rpy([0.1, 0.0, 0.2], [0.0, 0.0, 0.0])


def sibling_mount() -> Scene:
    """A laser mounted beside the body frame: body camera_link, laser a sibling on base_link."""
    recs: list[Record] = [tf(T0_NS, "base_link", "laser", LASER_ON_BASE, static=True),
                          tf(T0_NS, "base_link", "camera_link", CAMERA_ON_BASE, static=True)]
    for k in range(201):
        recs.append(tf(T0_NS + k * 20_000_000, "odom", "base_link", _driving(k * 0.02)))
    for k in range(78):
        t = 0.03 + k * 0.05
        recs.append(scan_at(T0_NS + int(round(t * 1e9)), "laser", _driving(t) @ LASER_ON_BASE))
    return Scene(sorted(recs, key=lambda r: r.t_ns),
                 {"pose": {"world_frame": "odom", "body_frame": "camera_link"}})


def odometry_pose() -> Scene:
    """A platform whose pose is a nav_msgs/Odometry topic; TF holds only the laser's mount."""
    recs: list[Record] = [tf(T0_NS, "base_link", "laser", LASER_ON_BASE, static=True)]
    for k in range(201):
        p = _driving(k * 0.02)
        recs.append(Odometry(T0_NS + k * 20_000_000, "odom", "base_link", p[:3, 3].copy(),
                             matrix_to_quat_xyzw(p[:3, :3])))
    for k in range(78):
        t = 0.03 + k * 0.05
        recs.append(scan_at(T0_NS + int(round(t * 1e9)), "laser", _driving(t) @ LASER_ON_BASE))
    return Scene(sorted(recs, key=lambda r: r.t_ns), {})


def depth_camera() -> Scene:
    """A depth camera on a mast (optical frame), a PointCloud2 at 10 Hz with NaN misses."""
    # camera_link: x forward; camera_optical: z forward, x right, y down
    optical = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0],
                        [0.0, 0.0, 0.0, 1.0]])
    mast = pose_from_rpy([0.0, 0.0, 1.1], [0.0, 0.5, 0.0])
    recs: list[Record] = [tf(T0_NS, "base_link", "camera_link", mast, static=True),
                          tf(T0_NS, "camera_link", "camera_optical", optical, static=True)]
    for k in range(101):
        recs.append(tf(T0_NS + k * 20_000_000, "odom", "base_link", _driving(k * 0.02)))
    for k in range(19):
        t = 0.05 + k * 0.1
        recs.append(cloud_at(T0_NS + int(round(t * 1e9)), "camera_optical",
                             _driving(t) @ mast @ optical))
    return Scene(sorted(recs, key=lambda r: r.t_ns), {})


SCENES = {"tilting_unit": tilting_unit, "fixed_sensor": fixed_sensor,
          "sibling_mount": sibling_mount, "slash_frames": slash_frames,
          "prefixed_frames": prefixed_frames, "tf_gap": tf_gap, "odometry_pose": odometry_pose,
          "depth_camera": depth_camera}

__all__ = ["SCENES", "Scene", "cast", "height_at", "invert_pose", "transform_points"]
