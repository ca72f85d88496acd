"""The AUBO i3 model: Pinocchio model from models/aubo_i3.urdf, limits, payload."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from fault_monitor.resources import share_path

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint",
)
NUM_JOINTS = len(JOINT_NAMES)
# Manufacturer's home pose (ROS 2 driver).
HOME = np.array([0.0, -0.26179, 1.74532, 0.436, 1.57, 0.0])
# MoveIt joint limits (URDF has no acceleration field).
ACCELERATION_LIMIT = np.array([30.0, 30.0, 30.0, 25.0, 25.0, 25.0])
MAX_PAYLOAD_KG = 3.0
# Payload modelled as a 6 cm sphere whose centre is 5 cm out of the flange along tool z.
PAYLOAD_COM = np.array([0.0, 0.0, 0.05])
PAYLOAD_RADIUS = 0.03
# Rotor inertia reflected through the gearbox (kg m^2): chosen, order of a 100:1 harmonic
# drive on the i-series joint motors. It dominates the wrist's tiny link inertia, as on
# real arms, and keeps the 0.1 ms integration well conditioned.
ARMATURE = np.array([0.20, 0.20, 0.12, 0.03, 0.03, 0.03])
# Viscous joint friction (N m s/rad): chosen, of the order of a harmonic-drive joint's
# (10-15 % of rated torque at full speed). The controller compensates its nominal value;
# it is also what slows a joint whose actuator has failed (F7) as it falls. Nominal: a plant
# with model mismatch (sim_joint/mismatch.py) has its own, in Robot.friction.
VISCOUS_FRICTION = np.array([8.0, 8.0, 6.0, 1.5, 1.5, 1.5])

URDF_PATH = "models/aubo_i3.urdf"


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
    if payload_kg > 0.0:
        inertia = pin.Inertia.FromSphere(payload_kg, PAYLOAD_RADIUS)
        placement = pin.SE3(np.eye(3), PAYLOAD_COM)
        model.inertias[NUM_JOINTS] = model.inertias[NUM_JOINTS] + placement.act(inertia)


def gravity_torque(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Generalised gravity G(q) in N m."""
    return np.array(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), np.asarray(q, float)))
