"""The monitor's model of the arm: rigid-body dynamics from a URDF, plus what a URDF lacks.

The residual front end (residuals.py) compares the measured torque with what this model
predicts at the SENSED state. The model comes from URDF text: the shipped
models/aubo_i3.urdf by default, a file or the text of a `robot_description` parameter, or
the /robot_description topic (robot_state_publisher's convention). A URDF has no reflected
rotor inertia and no payload, and its friction is rarely right, so those are parameters
with the documented defaults of the simulated AUBO i3 (README "The simulated arm").

Everything is checked before the model is used; `RobotModelError` names the problem:
text that is not URDF, joints that differ from the monitored ones, a payload outside the
arm's rating, NaN or negative masses and inertias, friction or armature of the wrong length.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from fault_monitor.resources import share_path

DEFAULT_URDF = "models/aubo_i3.urdf"
# Chosen for the AUBO i3 (README): reflected rotor inertia of a ~100:1 harmonic drive and
# viscous joint friction of 10-15 % of rated torque at full speed; the simulator uses them too.
DEFAULT_ARMATURE = (0.20, 0.20, 0.12, 0.03, 0.03, 0.03)          # kg m^2
DEFAULT_VISCOUS_FRICTION = (8.0, 8.0, 6.0, 1.5, 1.5, 1.5)         # N m s / rad
RATED_PAYLOAD_KG = 3.0
# A payload is a 6 cm sphere whose centre lies 5 cm out of the flange along tool z.
PAYLOAD_COM = (0.0, 0.0, 0.05)
PAYLOAD_RADIUS = 0.03


def add_payload(model: pin.Model, payload_kg: float, com: tuple[float, ...] = PAYLOAD_COM) -> None:
    """Add a payload (the documented sphere, centred at `com` in the last link's frame) to the last link."""
    if payload_kg > 0.0:
        sphere = pin.Inertia.FromSphere(payload_kg, PAYLOAD_RADIUS)
        placement = pin.SE3(np.eye(3), np.asarray(com, dtype=np.float64))
        model.inertias[model.njoints - 1] = model.inertias[model.njoints - 1] + placement.act(sphere)


class RobotModelError(ValueError):
    """The robot description or a model parameter cannot be used; the message says why."""


@dataclass(frozen=True)
class RobotParameters:
    """What the monitor is told about the arm beyond its URDF."""

    payload_kg: float = 0.0
    rated_payload_kg: float = RATED_PAYLOAD_KG
    friction: tuple[float, ...] = DEFAULT_VISCOUS_FRICTION
    armature: tuple[float, ...] = DEFAULT_ARMATURE
    payload_com: tuple[float, ...] = PAYLOAD_COM

    def check(self, joints: int) -> None:
        if not (math.isfinite(self.rated_payload_kg) and self.rated_payload_kg >= 0):
            raise RobotModelError(f"rated payload must be finite and >= 0, got {self.rated_payload_kg}")
        if not (math.isfinite(self.payload_kg) and 0.0 <= self.payload_kg <= self.rated_payload_kg):
            raise RobotModelError(
                f"payload {self.payload_kg} kg outside the arm's rating 0..{self.rated_payload_kg} kg")
        for name in ("friction", "armature"):
            values = getattr(self, name)
            if len(values) != joints:
                raise RobotModelError(f"{name} needs {joints} values (one per joint), got {len(values)}")
            if not all(math.isfinite(v) and v >= 0 for v in values):
                raise RobotModelError(f"{name} values must be finite and >= 0, got {list(values)}")
        if len(self.payload_com) != 3 or not all(math.isfinite(v) for v in self.payload_com):
            raise RobotModelError(f"payload_com needs 3 finite values, got {list(self.payload_com)}")


@dataclass
class RobotModel:
    """A checked Pinocchio model whose joint order is the monitored joints' order."""

    model: pin.Model
    joints: tuple[str, ...]
    parameters: RobotParameters
    torque_limit: np.ndarray
    source: str                                   # where the URDF came from, for messages
    identified: str = ""                          # the calibration its dynamics come from ("" : the URDF's own)
    friction: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.friction = np.asarray(self.parameters.friction, dtype=np.float64)

    @property
    def calibration_note(self) -> str:
        """What /diagnostics says of the residuals' dynamics: identified, or the URDF's and why that is risky."""
        if self.identified:
            return f"identified ({self.identified})"
        return ("none: the URDF's dynamics; no real arm equals its URDF, and on healthy arms 5-20 % off it the "
                "residuals then claim faults that `calibrate` on a healthy bag removes (README 'Model mismatch')")

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.array(pin.computeGeneralizedGravity(self.model, self.model.createData(), np.asarray(q, float)))


def read_urdf(description: str | Path | None, source: str | None = None) -> tuple[str, str]:
    """(URDF text, source) from None (the shipped URDF), a file path, or URDF text itself.

    With `source` (e.g. a topic name) the description is always the text itself.
    """
    if source is not None:
        return str(description or ""), source
    if description is None or (isinstance(description, str) and not description.strip()):
        path = share_path(DEFAULT_URDF)
        return path.read_text(), str(path)
    text = str(description)
    if isinstance(description, Path) or not text.lstrip().startswith("<"):
        path = Path(text)
        if not path.is_file():
            raise RobotModelError(f"robot_description: {text[:200]!r} is neither URDF text nor a file")
        try:
            return path.read_text(), str(path)
        except (OSError, UnicodeDecodeError) as exc:
            raise RobotModelError(f"robot_description: cannot read {path} ({exc})") from None
    return text, "robot_description text"


def build_robot_model(description: str | Path | None, joints: tuple[str, ...] | list[str],
                      parameters: RobotParameters = RobotParameters(), source: str | None = None) -> RobotModel:
    """Build the monitor's model of the arm; raises RobotModelError naming what is wrong.

    `source` names where URDF text came from (a topic); without it a description that does
    not start with '<' is a file path.
    """
    text, source = read_urdf(description, source)
    if "<robot" not in text:
        raise RobotModelError(f"{source}: not URDF (no <robot> element)")
    _check_inertial_numbers(text, source)
    try:
        full = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise RobotModelError(f"{source}: not a valid URDF ({str(exc).splitlines()[0][:200]})") from None
    names = tuple(full.names[i] for i in range(1, full.njoints))
    wanted = tuple(joints)
    missing = [n for n in wanted if n not in names]
    extra = [n for n in names if n not in wanted]
    if missing or extra:
        raise RobotModelError(f"{source}: its joints {list(names)} do not match the monitored joints {list(wanted)}"
                              + (f" (missing {missing})" if missing else "")
                              + (f" (not monitored {extra})" if extra else ""))
    if any(full.joints[i].nv != 1 for i in range(1, full.njoints)):
        raise RobotModelError(f"{source}: every monitored joint must be a 1-DoF joint (revolute or prismatic)")
    _check_inertias(full, source)
    parameters.check(len(names))
    if names != wanted:
        raise RobotModelError(f"{source}: joint order {list(names)} differs from the monitored order {list(wanted)}; "
                              "list the joints in the URDF's order")
    model = full.copy()
    add_payload(model, parameters.payload_kg, parameters.payload_com)
    model.armature[:] = np.asarray(parameters.armature, dtype=np.float64)
    limit = np.array(model.effortLimit, dtype=np.float64)
    if not np.all(np.isfinite(limit)) or np.any(limit <= 0):
        raise RobotModelError(f"{source}: every joint needs a positive effort limit (<limit effort=...>), got "
                              f"{limit.tolist()}")
    return RobotModel(model=model, joints=names, parameters=parameters, torque_limit=limit, source=source)


def _check_inertias(model: pin.Model, source: str) -> None:
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        mass = float(inertia.mass)
        rotational = np.asarray(inertia.inertia, dtype=np.float64)
        where = f"{source}: body of joint {model.names[i]}"
        if not math.isfinite(mass) or mass < 0:
            raise RobotModelError(f"{where}: mass {mass} must be finite and >= 0")
        if not np.all(np.isfinite(rotational)) or not np.all(np.isfinite(inertia.lever)):
            raise RobotModelError(f"{where}: NaN or infinite inertia")
        if np.linalg.eigvalsh(0.5 * (rotational + rotational.T)).min() < -1e-12:
            raise RobotModelError(f"{where}: inertia matrix is not positive semi-definite")


INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _check_inertial_numbers(text: str, source: str) -> None:
    """Every <inertial> number must parse and be finite (urdfdom only logs bad ones and goes on)."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise RobotModelError(f"{source}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"{source}: not URDF (root element <{root.tag}>)")
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"{source}: link {link.get('name')}"
        mass = inertial.find("mass")
        inertia = inertial.find("inertia")
        texts = [("mass", mass.get("value") if mass is not None else None)]
        texts += [(k, inertia.get(k) if inertia is not None else None) for k in INERTIA_KEYS]
        for name, value in texts:
            try:
                number = float(value)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise RobotModelError(f"{where}: {name} = {value!r} is not a number") from None
            if not math.isfinite(number):
                raise RobotModelError(f"{where}: {name} is NaN or infinite")
            if name == "mass" and number < 0:
                raise RobotModelError(f"{where}: mass {number} must be >= 0")
