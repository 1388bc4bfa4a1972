"""The robot model of LAURON III: leg and head kinematics, mounts and body pose helpers.

Everything geometric comes from the configuration (``config.robot``); :class:`RobotModel` bundles
it for the simulator and the pose estimation. Frames (docs/robot.md): ``odom`` is the world, z
up; ``base_link`` is the body, x forward, y left, z up; ``imu_link`` and ``head_base`` are fixed
in base_link; ``laser_link`` and ``ir_link`` move with the head; ``{leg}_foot`` sits at a sole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aigtool.config import RobotConfig
from aigtool.robot.head import HeadGeometry, beam_frame, head_aim, head_beams, head_geometry
from aigtool.robot.kinematics import (
    LEG_JOINT_NAMES,
    LegGeometry,
    leg_angles_from_joint_state,
    leg_fk,
    leg_geometries,
    leg_ik,
    legs_fk,
    legs_ik,
    nominal_feet_m,
)

__all__ = [
    "FRAME_BASE", "FRAME_HEAD_BASE", "FRAME_IMU", "FRAME_IR", "FRAME_LASER", "FRAME_WORLD",
    "HEAD_JOINT_NAMES", "JOINT_NAMES", "LEG_JOINT_NAMES", "HeadGeometry", "LegGeometry",
    "RobotModel", "beam_frame", "foot_frame", "head_aim", "head_beams", "head_geometry",
    "leg_angles_from_joint_state", "leg_fk", "leg_geometries", "leg_ik", "legs_fk", "legs_ik",
    "nominal_feet_m",
]

FRAME_WORLD = "odom"
FRAME_BASE = "base_link"
FRAME_IMU = "imu_link"
FRAME_HEAD_BASE = "head_base"
FRAME_LASER = "laser_link"
FRAME_IR = "ir_link"

HEAD_JOINT_NAMES: tuple[str, ...] = ("head_pan", "head_tilt")
JOINT_NAMES: tuple[str, ...] = LEG_JOINT_NAMES + HEAD_JOINT_NAMES
"""The 20 joints in the order of the serial encoder frame and of the simulator's JointState."""


def foot_frame(leg: str) -> str:
    """Return the frame name of a leg's foot force sensor, e.g. ``"LF_foot"``."""
    return f"{leg}_foot"


@dataclass(frozen=True)
class RobotModel:
    """The geometry of one robot: six legs, the head, the IMU mount and the nominal stance.

    Build it with :meth:`from_config`.
    """

    legs: tuple[LegGeometry, ...]
    head: HeadGeometry
    imu_mount_m: tuple[float, float, float]
    nominal_feet_m: NDArray[np.float64]  # (6, 3) in base_link, LEG_NAMES order
    body_height_m: float
    mass_kg: float
    max_speed_mps: float

    @classmethod
    def from_config(cls, robot: RobotConfig) -> RobotModel:
        """Return the model of a ``config.robot`` table."""
        feet = nominal_feet_m(robot)
        feet.flags.writeable = False
        return cls(legs=leg_geometries(robot), head=head_geometry(robot.head),
                   imu_mount_m=(robot.imu_x_m, robot.imu_y_m, robot.imu_z_m),
                   nominal_feet_m=feet, body_height_m=robot.body_height_m,
                   mass_kg=robot.mass_kg, max_speed_mps=robot.max_speed_mps)

    def feet_fk(self, angles_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return sole positions (..., 6, 3) in base_link for leg angles (..., 6, 3)."""
        return legs_fk(angles_rad, self.legs)

    def feet_ik(self, feet_m: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Return leg angles (..., 6, 3) and reachability (..., 6) for soles (..., 6, 3)."""
        return legs_ik(feet_m, self.legs)
