"""Plant-versus-model mismatch: the simulated arm differs from the model its controller uses.

No real arm equals its URDF. With a ModelMismatch of relative magnitude m > 0 the PLANT (the
arm the dynamics integrate) is the nominal model perturbed, deterministically from the
mismatch's seed, with u drawn uniform in [-1, 1] independently for every quantity:

  each link's mass                     x (1 + u m)
  each link's centre of mass           each coordinate shifted by u m L, L the link's
                                       characteristic length: the distance to the next
                                       joint, at least 5 cm (wrist3_Link: 5 cm)
  each link's rotational inertia       x (1 + u m)  (about its centre of mass, every
                                       entry: the tensor stays physical)
  each joint's viscous friction        x (1 + u m)
  each joint's reflected rotor inertia x (1 + u m)
  the payload                          true mass = estimate x (1 + u m), clipped to 0..3 kg

The controller (computed torque, friction compensation, drive speed limiter) and the fault
monitor know only the nominal model and the payload ESTIMATE (SimConfig.payload_kg).
Magnitude 0 (the default) is the nominal arm exactly: the simulator then uses one model.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from sim_joint.robot import MAX_PAYLOAD_KG, NUM_JOINTS, Robot, attach_payload, load_robot

MAX_MISMATCH = 0.5
MIN_LINK_LENGTH_M = 0.05
# Keeps the perturbation's random stream apart from the noise stream of the same seed.
_STREAM_TAG = 0x6D69736D


@dataclass(frozen=True)
class ModelMismatch:
    """Relative magnitude of the plant's deviation from the nominal model, and its seed."""

    magnitude: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.magnitude) and 0.0 <= self.magnitude <= MAX_MISMATCH):
            raise ValueError(f"model mismatch must lie in [0, {MAX_MISMATCH}], got {self.magnitude}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"model mismatch seed must be an integer >= 0, got {self.seed!r}")

    @property
    def active(self) -> bool:
        return self.magnitude > 0.0

    def draws(self) -> dict[str, np.ndarray]:
        """Return the u in [-1, 1] of every perturbed quantity, fixed by the seed alone.

        The magnitude scales them: the same seed at 5 % and 10 % perturbs in the same directions.
        """
        rng = np.random.default_rng([int(self.seed), _STREAM_TAG])
        return {"mass": rng.uniform(-1, 1, NUM_JOINTS), "com": rng.uniform(-1, 1, (NUM_JOINTS, 3)),
                "inertia": rng.uniform(-1, 1, NUM_JOINTS), "friction": rng.uniform(-1, 1, NUM_JOINTS),
                "armature": rng.uniform(-1, 1, NUM_JOINTS), "payload": rng.uniform(-1, 1, 1)}

    def plant_payload(self, estimate_kg: float) -> float:
        """Return the payload the plant really carries when the controller is told `estimate_kg`."""
        if not self.active:
            return estimate_kg
        factor = 1.0 + float(self.draws()["payload"][0]) * self.magnitude
        return float(np.clip(estimate_kg * factor, 0.0, MAX_PAYLOAD_KG))

    def to_dict(self) -> dict:
        return asdict(self)


def link_lengths(model: pin.Model) -> np.ndarray:
    """Each moving link's characteristic length: the distance to the next joint (>= 5 cm)."""
    lengths = np.full(NUM_JOINTS, MIN_LINK_LENGTH_M)
    for link in range(1, NUM_JOINTS):  # link i is joint i's child; joint i+1 sits on it
        lengths[link - 1] = max(MIN_LINK_LENGTH_M, float(np.linalg.norm(model.jointPlacements[link + 1].translation)))
    return lengths


def plant_robot(mismatch: ModelMismatch, payload_estimate_kg: float) -> Robot:
    """Build the perturbed arm carrying its true payload (the nominal arm when magnitude is 0)."""
    if not mismatch.active:
        return load_robot(payload_estimate_kg)
    m, u = mismatch.magnitude, mismatch.draws()
    plant = load_robot(0.0)
    model = plant.model
    lengths = link_lengths(model)
    for j in range(NUM_JOINTS):
        link = model.inertias[j + 1]
        mass = link.mass * (1.0 + u["mass"][j] * m)
        com = link.lever + u["com"][j] * m * lengths[j]
        rotational = link.inertia * (1.0 + u["inertia"][j] * m)
        model.inertias[j + 1] = pin.Inertia(mass, com, rotational)
    model.armature[:] = model.armature * (1.0 + u["armature"] * m)
    payload = mismatch.plant_payload(payload_estimate_kg)
    attach_payload(model, payload)
    return Robot(model=model, position_limit=plant.position_limit, velocity_limit=plant.velocity_limit,
                 torque_limit=plant.torque_limit, payload_kg=payload,
                 friction=plant.friction * (1.0 + u["friction"] * m))
