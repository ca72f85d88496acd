"""The AUBO i3 model: Pinocchio model from models/aubo_i3.urdf, limits, payload."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from fault_monitor.resources import share_path
from fault_monitor.robot_model import (DEFAULT_ARMATURE, DEFAULT_URDF, DEFAULT_VISCOUS_FRICTION, RATED_PAYLOAD_KG,
                                       add_payload)

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint",
)
NUM_JOINTS = len(JOINT_NAMES)
# Manufacturer's home pose (ROS 2 driver).
HOME = np.array([0.0, -0.26179, 1.74532, 0.436, 1.57, 0.0])
# MoveIt joint limits (URDF has no acceleration field).
ACCELERATION_LIMIT = np.array([30.0, 30.0, 30.0, 25.0, 25.0, 25.0])
# The documented arm (fault_monitor.robot_model, README): the simulated plant's nominal
# values are the monitor's defaults, defined once there. A plant with model mismatch
# (sim_joint/mismatch.py) has its own friction, in Robot.friction.
MAX_PAYLOAD_KG = RATED_PAYLOAD_KG
ARMATURE = np.array(DEFAULT_ARMATURE)            # reflected rotor inertia, kg m^2
VISCOUS_FRICTION = np.array(DEFAULT_VISCOUS_FRICTION)  # N m s/rad; also what slows a falling F7 joint
URDF_PATH = DEFAULT_URDF


@dataclass
class Robot:
    """A Pinocchio model of the arm, its viscous friction, and the limits the simulator enforces.

    The reflected rotor inertia is in model.armature.
    """

    model: pin.Model
    position_limit: np.ndarray
    velocity_limit: np.ndarray
    torque_limit: np.ndarray
    payload_kg: float
    friction: np.ndarray = field(default_factory=lambda: VISCOUS_FRICTION.copy())  # N m s/rad per joint

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES


def load_robot(payload_kg: float = 0.0, urdf: str | Path | None = None, armature: bool = True) -> Robot:
    """Build the arm; a payload (0-3 kg) is attached at the flange of wrist3_Link."""
    if not 0.0 <= payload_kg <= MAX_PAYLOAD_KG:
        raise ValueError(f"payload {payload_kg} kg outside 0..{MAX_PAYLOAD_KG} kg (the i3's rated payload)")
    path = Path(urdf) if urdf is not None else share_path(URDF_PATH)
    model = pin.buildModelFromUrdf(str(path))
    names = tuple(model.names[i] for i in range(1, model.njoints))
    if names != JOINT_NAMES:
        raise ValueError(f"{path}: expected joints {JOINT_NAMES}, found {names}")
    attach_payload(model, payload_kg)
    if armature:
        model.armature[:] = ARMATURE
    return Robot(
        model=model,
        position_limit=np.array(model.upperPositionLimit, dtype=float),
        velocity_limit=np.array(model.velocityLimit, dtype=float),
        torque_limit=np.array(model.effortLimit, dtype=float),
        payload_kg=payload_kg,
    )


def attach_payload(model: pin.Model, payload_kg: float) -> None:
    """Add a payload (the documented sphere out of the flange) to wrist3_Link's inertia."""
    add_payload(model, payload_kg)


def gravity_torque(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Generalised gravity G(q) in N m."""
    return np.array(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), np.asarray(q, float)))
