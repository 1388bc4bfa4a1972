"""Leg kinematics of LAURON III: joint angles <-> foot (sole) positions in base_link.

Each leg is a coxa (yaw about the body z axis) followed by two pitch joints, femur and tibia,
that move the foot in the vertical *leg plane* the coxa selects (docs/robot.md has a figure):

* coxa angle ``q1``: counter-clockwise seen from above, 0 = the leg points along the mount yaw;
  the leg's outward horizontal unit vector is ``u = (cos(yaw_m + q1), sin(yaw_m + q1), 0)``;
* femur angle ``q2``: elevation of the femur above the horizontal, positive lifts the knee;
* tibia angle ``q3``: knee flexion, the angle from the femur's direction to the tibia's,
  positive bends the foot down (0 = a straight leg).

So, with the coxa, femur and tibia lengths ``c, f, t`` and the mount point ``m``::

    foot = m + (c + f cos q2 + t cos(q2 - q3)) u + (f sin q2 + t sin(q2 - q3)) z

Inverse kinematics picks the knee-up branch (``q3 >= 0``), the posture of an insect leg. All
functions are vectorised over leading dimensions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from aigtool.config import LEG_NAMES, RobotConfig

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LEG_JOINTS: tuple[str, ...] = ("coxa", "femur", "tibia")
LEG_JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in LEG_JOINTS)
"""The 18 leg joints, legs in LEG_NAMES order x coxa, femur, tibia (as the serial protocol's
JOINT_NAMES, whose last two entries are the head's pan and tilt)."""

__all__ = [
    "LEG_JOINTS", "LEG_JOINT_NAMES", "LegGeometry", "leg_angles_from_joint_state", "leg_fk",
    "leg_ik", "legs_fk", "legs_ik", "leg_geometries", "nominal_feet_m", "prepare_legs_fk",
    "wrap_angle",
]


def wrap_angle(angle_rad: ArrayLike) -> F64:
    """Return angles wrapped into [-pi, pi), float64, same shape."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class LegGeometry:
    """One leg's mount and segments, in base_link (metres, radians).

    Build them from the configuration with :func:`leg_geometries`.
    """

    name: str
    mount_m: tuple[float, float, float]
    mount_yaw_rad: float
    coxa_m: float
    femur_m: float
    tibia_m: float
    coxa_limit_rad: float
    femur_min_rad: float
    femur_max_rad: float
    tibia_min_rad: float
    tibia_max_rad: float

    @property
    def reach_max_m(self) -> float:
        """Return the largest distance from the femur joint to the sole (straight leg)."""
        return self.femur_m + self.tibia_m

    @property
    def reach_min_m(self) -> float:
        """Return the smallest femur-joint-to-sole distance allowed by the knee limit."""
        q3 = min(max(self.tibia_max_rad, 0.0), math.pi)
        f, t = self.femur_m, self.tibia_m
        return math.sqrt(max(f * f + t * t + 2 * f * t * math.cos(q3), 0.0))

    def within_limits(self, angles_rad: ArrayLike) -> BoolArray:
        """Return True where joint angles (..., 3) respect this leg's joint limits."""
        q = np.asarray(angles_rad, dtype=np.float64)
        return ((np.abs(q[..., 0]) <= self.coxa_limit_rad)
                & (q[..., 1] >= self.femur_min_rad) & (q[..., 1] <= self.femur_max_rad)
                & (q[..., 2] >= self.tibia_min_rad) & (q[..., 2] <= self.tibia_max_rad))


def leg_geometries(robot: RobotConfig) -> tuple[LegGeometry, ...]:
    """Return the six legs' geometries (LEG_NAMES order) of a robot configuration."""
    out = []
    for name in LEG_NAMES:
        lc = robot.legs[name]
        out.append(LegGeometry(
            name=name, mount_m=(lc.mount_x_m, lc.mount_y_m, lc.mount_z_m),
            mount_yaw_rad=lc.mount_yaw_rad, coxa_m=robot.coxa_m, femur_m=robot.femur_m,
            tibia_m=robot.tibia_m, coxa_limit_rad=robot.coxa_limit_rad,
            femur_min_rad=robot.femur_min_rad, femur_max_rad=robot.femur_max_rad,
            tibia_min_rad=robot.tibia_min_rad, tibia_max_rad=robot.tibia_max_rad))
    return tuple(out)


def nominal_feet_m(robot: RobotConfig) -> F64:
    """Return the nominal stance foot positions in base_link, shape (6, 3), LEG_NAMES order.

    Front and rear feet at x = +-stance_x_m, middle feet at the middle legs' mount x; all at
    y = +-stance_y_m and z = -body_height_m (flat ground under a level body).
    """
    feet = np.empty((len(LEG_NAMES), 3))
    for i, name in enumerate(LEG_NAMES):
        side = 1.0 if name[0] == "L" else -1.0
        x = {"F": robot.stance_x_m, "M": robot.legs[name].mount_x_m,
             "R": -robot.stance_x_m}[name[1]]
        feet[i] = (x, side * robot.stance_y_m, -robot.body_height_m)
    return feet


def leg_fk(angles_rad: ArrayLike, leg: LegGeometry) -> F64:
    """Return the foot (sole) positions in base_link for joint angles of one leg.

    Parameters
    ----------
    angles_rad : array_like, shape (..., 3)
        Coxa, femur, tibia angles in radians (conventions in the module docstring).
    leg : LegGeometry

    Returns
    -------
    ndarray, shape (..., 3), float64
        Sole positions in metres, frame base_link.
    """
    q = np.asarray(angles_rad, dtype=np.float64)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    heading = leg.mount_yaw_rad + q1
    radial = leg.coxa_m + leg.femur_m * np.cos(q2) + leg.tibia_m * np.cos(q2 - q3)
    height = leg.femur_m * np.sin(q2) + leg.tibia_m * np.sin(q2 - q3)
    mx, my, mz = leg.mount_m
    return np.stack([mx + radial * np.cos(heading), my + radial * np.sin(heading),
                     mz + height], -1)


def leg_ik(foot_m: ArrayLike, leg: LegGeometry) -> tuple[F64, BoolArray]:
    """Return the knee-up joint angles that put one leg's sole at given points.

    Parameters
    ----------
    foot_m : array_like, shape (..., 3)
        Sole positions in base_link, metres.
    leg : LegGeometry

    Returns
    -------
    angles_rad : ndarray, shape (..., 3), float64
        Coxa, femur, tibia angles. Where a point is out of reach the angles are those of the
        nearest point on the reach sphere in the same direction (a stretched or folded leg).
    reachable : ndarray, shape (...,), bool
        True where the point is reached exactly and every joint is within its limits.

    Notes
    -----
    The coxa angle is the direction of the foot seen from the mount; a foot closer to the
    vertical through the mount than the coxa length gives a negative radial distance in the
    leg plane, which the formulas handle (it is still the knee-up solution).
    """
    p = np.asarray(foot_m, dtype=np.float64)
    d = p - np.asarray(leg.mount_m)
    q1 = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - leg.mount_yaw_rad)
    radial = np.hypot(d[..., 0], d[..., 1]) - leg.coxa_m
    height = d[..., 2]
    dist = np.hypot(radial, height)
    f, t = leg.femur_m, leg.tibia_m
    lo, hi = abs(f - t), f + t
    in_reach = (dist >= lo - 1e-12) & (dist <= hi + 1e-12)
    dist_c = np.clip(dist, lo, hi)
    cos_q3 = np.clip((dist_c * dist_c - f * f - t * t) / (2 * f * t), -1.0, 1.0)
    q3 = np.arccos(cos_q3)
    q2 = np.arctan2(height, radial) + np.arctan2(t * np.sin(q3), f + t * np.cos(q3))
    angles = np.stack([q1, wrap_angle(q2), q3], -1)
    return angles, in_reach & leg.within_limits(angles)


_last_table: tuple[tuple[LegGeometry, ...], tuple[F64, ...]] | None = None
"""The table of the legs last asked for (a robot model keeps its legs): built once per model,
not at every call of :func:`legs_fk`, which runs at every joint sample of a live session."""


def _legs_table(legs: tuple[LegGeometry, ...]) -> tuple[F64, ...]:
    """Return the rows mount yaw, coxa, femur, tibia, mount x, y, z, each (n_legs,), read-only."""
    global _last_table
    last = _last_table  # one read: another thread may replace it
    if last is not None and last[0] is legs:
        return last[1]
    table = _build_legs_table(legs)
    table.flags.writeable = False
    rows = tuple(table)  # the views made once, not at every call
    _last_table = (legs, rows)
    return rows


def _build_legs_table(legs: tuple[LegGeometry, ...]) -> F64:
    return np.array([[leg.mount_yaw_rad for leg in legs], [leg.coxa_m for leg in legs],
                     [leg.femur_m for leg in legs], [leg.tibia_m for leg in legs],
                     [leg.mount_m[0] for leg in legs], [leg.mount_m[1] for leg in legs],
                     [leg.mount_m[2] for leg in legs]])


_FK_MEMO: dict[tuple[int, int, bytes], tuple[tuple[LegGeometry, ...], F64]] = {}
"""The soles of the last few single joint samples, keyed on the legs (held in the value, so
that their id stays theirs) and the angles' bytes."""
FK_MEMO_SIZE = 8


def legs_fk(angles_rad: ArrayLike, legs: tuple[LegGeometry, ...]) -> F64:
    """Return the sole positions (..., 6, 3) in base_link for all legs' angles (..., 6, 3).

    The formula of :func:`leg_fk`, evaluated for all legs at once. The three coordinates are
    written into one array (``np.stack`` cost a live session's joint sample more than the
    formula), and ``q2 - q3`` is taken once: the same operations on the same values.

    One joint sample's soles (angles of shape (1, 6, 3) or (6, 3)) are kept for a few later
    calls with the same angles, bit for bit (a copy comes back): a live session computes them
    when the joint frame arrives (:func:`prepare_legs_fk`), before the foot frame of its
    control tick releases it to the pipeline (docs/live.md).
    """
    q = np.asarray(angles_rad, dtype=np.float64)
    if q.shape not in ((1, 6, 3), (6, 3)):
        return _legs_fk(q, legs)
    key = (id(legs), q.shape[0], q.tobytes())
    hit = _FK_MEMO.get(key)
    if hit is not None and hit[0] is legs:
        return hit[1].copy()
    out = _legs_fk(q, legs)
    if len(_FK_MEMO) >= FK_MEMO_SIZE:
        try:
            del _FK_MEMO[next(iter(_FK_MEMO))]  # the oldest
        except (RuntimeError, KeyError, StopIteration):  # another thread changed it meanwhile
            _FK_MEMO.clear()
    _FK_MEMO[key] = (legs, out.copy())
    return out


def prepare_legs_fk(angles_rad: ArrayLike, legs: tuple[LegGeometry, ...]) -> None:
    """Compute one joint sample's soles ahead of :func:`legs_fk` asking for them; return None."""
    legs_fk(np.asarray(angles_rad, dtype=np.float64).reshape(1, 6, 3), legs)


def _legs_fk(q: F64, legs: tuple[LegGeometry, ...]) -> F64:
    yaw, coxa, femur, tibia, mx, my, mz = _legs_table(legs)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    heading = yaw + q1
    knee = q2 - q3
    radial = coxa + femur * np.cos(q2) + tibia * np.cos(knee)
    height = femur * np.sin(q2) + tibia * np.sin(knee)
    out = np.empty((*heading.shape, 3))
    out[..., 0] = mx + radial * np.cos(heading)
    out[..., 1] = my + radial * np.sin(heading)
    out[..., 2] = mz + height
    return out


def legs_ik(feet_m: ArrayLike, legs: tuple[LegGeometry, ...]) -> tuple[F64, BoolArray]:
    """Return joint angles (..., 6, 3) and reachability (..., 6) for sole positions (..., 6, 3)."""
    p = np.asarray(feet_m, dtype=np.float64)
    pairs = [leg_ik(p[..., i, :], leg) for i, leg in enumerate(legs)]
    return (np.stack([a for a, _ in pairs], -2), np.stack([r for _, r in pairs], -1))


def leg_angles_from_joint_state(names: tuple[str, ...], position_rad: ArrayLike) -> F64:
    """Return the (6, 3) leg joint angles held in one JointState's names and positions.

    Parameters
    ----------
    names : tuple of str
        Joint names of the message, any order; must contain all 18 of :data:`LEG_JOINT_NAMES`.
    position_rad : array_like, shape (len(names),)

    Raises
    ------
    ValueError
        A leg joint is missing (the message names it), or the lengths differ.
    """
    pos = np.asarray(position_rad, dtype=np.float64)
    if pos.shape != (len(names),):
        raise ValueError(f"leg_angles_from_joint_state: {len(names)} names but positions of "
                         f"shape {pos.shape}")
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in LEG_JOINT_NAMES if n not in index]
    if missing:
        raise ValueError(f"leg_angles_from_joint_state: joint state lacks {', '.join(missing)}")
    return pos[[index[n] for n in LEG_JOINT_NAMES]].reshape(len(LEG_NAMES), 3)
