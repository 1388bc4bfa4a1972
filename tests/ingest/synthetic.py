"""A synthetic record stream for the tests of the log formats: :func:`synthetic_records`."""

from __future__ import annotations

import math

import numpy as np

from aigtool.config import LEG_NAMES
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    LaserScan,
    Odometry,
    PointCloud,
    Range,
    Record,
    ScanRequest,
    Transform,
)

_JOINTS = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in ("coxa", "femur", "tibia")) + (
    "head_pan", "head_tilt")


def _f32(x: float) -> float:
    return float(np.float32(x))


def synthetic_records(duration_s: float, *, t0_ns: int = 1_000_000_000,
                      with_pose: bool = True, extras: bool = True) -> list[Record]:
    """Return a deterministic stream of every record type at LAURON's rates, in time order.

    For the tests of the log formats, not a simulation: values are smooth functions
    of time chosen to survive every format exactly (float32 where a message stores float32,
    serial quantisation aside). Rates: joint encoders (20 joints), foot forces (6 legs) and IMU
    50 Hz, laser 100 Hz, IR 10 Hz; /tf_static at the start; with `with_pose` /tf odom ->
    base_link 50 Hz; with `extras` odometry 10 Hz, a LaserScan and a PointCloud at 1 Hz and a
    ScanRequest every 10 s.

    Parameters
    ----------
    duration_s : float
        Length of the stream, seconds.
    t0_ns : int
        Time of the first record, ns.
    with_pose, extras : bool
        Include /tf, and the low-rate extra types.
    """
    out: list[tuple[int, int, Record]] = []
    step_ns = 10_000_000  # 100 Hz base tick
    n = int(round(duration_s * 100))
    out.append((t0_ns, 0, Transform(t0_ns, "base_link", "imu_link",
                                    np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 0.0, 1.0]),
                                    True)))
    out.append((t0_ns, 1, Transform(t0_ns, "base_link", "head_base",
                                    np.array([0.3, 0.0, 0.06]), np.array([0.0, 0.0, 0.0, 1.0]),
                                    True)))
    order = 2
    for k in range(n):
        t = t0_ns + k * step_ns
        s = k * 0.01
        if k % 2 == 0:
            pos = np.array([0.3 * math.sin(s + 0.1 * j) for j in range(20)])
            out.append((t, order, JointState(t, _JOINTS, pos)))
            for i, leg in enumerate(LEG_NAMES):
                f = 40.0 + 30.0 * math.sin(s * 3 + i)
                out.append((t, order + 1 + i, FootForce(t, leg, np.array([0.5, -0.25, f]))))
            out.append((t, order + 7, Imu(t, "imu_link", None,
                                          np.array([0.01 * math.sin(s), 0.02, -0.01]),
                                          np.array([0.1, -0.2, 9.81 + 0.05 * math.cos(s)]))))
            if with_pose:
                out.append((t, order + 8, Transform(t, "odom", "base_link",
                                                    np.array([0.05 * s, 0.0, 0.15]),
                                                    np.array([0.0, 0.0, math.sin(s / 20),
                                                              math.cos(s / 20)]))))
        out.append((t, order + 9, Range(t, "laser", "laser_link", _f32(0.4 + 0.1 * math.sin(s)),
                                        _f32(0.2), _f32(5.0), _f32(0.002))))
        if k % 10 == 5:
            out.append((t, order + 10, Range(t, "ir", "ir_link", _f32(0.3 + 0.05 * math.sin(s)),
                                             _f32(0.1), _f32(0.8), _f32(0.05))))
        if extras and k % 10 == 3:
            out.append((t, order + 11, Odometry(t, "odom", "base_link",
                                                np.array([0.05 * s, 0.01, 0.15]),
                                                np.array([0.0, 0.0, 0.0, 1.0]))))
        if extras and k % 100 == 50:
            ranges = np.array([_f32(1.0 + 0.01 * j) for j in range(60)])
            ranges[7] = math.inf
            out.append((t, order + 12, LaserScan(t, "scan_link", _f32(-1.0), _f32(2.0 / 59),
                                                 _f32(0.1), _f32(30.0), ranges)))
            pts = np.array([[_f32(0.5 + 0.01 * j), _f32(-0.2), _f32(0.01 * j)]
                            for j in range(40)])
            out.append((t, order + 13, PointCloud(t, "cloud_link", pts)))
        if extras and k % 1000 == 999:
            out.append((t, order + 14, ScanRequest(t, np.array([0.5, 0.25]), 0.3)))
        order += 15
    return [r for _, _, r in sorted(out, key=lambda x: (x[0], x[1]))]
