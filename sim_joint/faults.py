"""Sensor and actuator faults of one joint, their severities, and how they act in the loop.

Sensor:   y = lambda * q + f_b        (the controller and /joint_states see y)
Actuator: tau = rho * tau_cmd + f_a   (the arm receives tau; the torque sensor measures it)
FaultState.sensor_output / actuator_output are these equations as the simulator's loop
applies them (with the encoder's noise and quantisation, and the drive's saturation).

Severity ranges (chosen, documented in README "Fault model"): gain errors of 5-25 % on
the sensor and 10-50 % on the actuator, sensor offsets of 1-3 degrees, actuator offsets
of 2-6 % of the joint's torque limit, each offset with a random sign. A sensor malfunction is
lambda = 0 with f_b = the last good reading (the encoder freezes); an actuator
malfunction is rho = 0, f_a = 0 (the joint goes limp).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fault_monitor.labels import FaultKind, FaultLabel, HEALTHY, get_label, label_for_kinds

SENSOR_GAIN_RANGE = (0.75, 0.95)
SENSOR_OFFSET_RANGE_RAD = (math.radians(1.0), math.radians(3.0))
ACTUATOR_GAIN_RANGE = (0.50, 0.90)
ACTUATOR_OFFSET_RANGE_FRACTION = (0.02, 0.06)  # of the joint's torque limit

# The paper protocol's fixed table (the seed's Tables 1-3 are not available to us): the
# middle of each range.
NOMINAL_SENSOR_GAIN = 0.85
NOMINAL_SENSOR_OFFSET_RAD = math.radians(2.0)
NOMINAL_ACTUATOR_GAIN = 0.70
NOMINAL_ACTUATOR_OFFSET_FRACTION = 0.04


@dataclass(frozen=True)
class JointFault:
    """Fault parameters of one joint. The defaults are a healthy joint."""

    sensor_gain: float = 1.0      # lambda
    sensor_offset: float = 0.0    # f_b, rad
    actuator_gain: float = 1.0    # rho
    actuator_offset: float = 0.0  # f_a, N m
    freeze_sensor: bool = False   # lambda = 0: f_b is set to the reading at onset

    @property
    def label(self) -> FaultLabel:
        return label_of(self)

    def to_dict(self) -> dict:
        return asdict(self)


HEALTHY_JOINT = JointFault()


def _kind(gain: float, offset: float) -> FaultKind:
    if gain == 0.0:
        return FaultKind.MALFUNCTION
    if gain != 1.0:
        return FaultKind.GAIN
    if offset != 0.0:
        return FaultKind.OFFSET
    return FaultKind.HEALTHY


def sensor_kind(fault: JointFault) -> FaultKind:
    return _kind(fault.sensor_gain, fault.sensor_offset)


def actuator_kind(fault: JointFault) -> FaultKind:
    return _kind(fault.actuator_gain, fault.actuator_offset)


def label_of(fault: JointFault) -> FaultLabel:
    """Return the F-label a set of fault parameters belongs to (raises if F1..F10 has none)."""
    return label_for_kinds(sensor_kind(fault), actuator_kind(fault))


def validate(fault: JointFault) -> None:
    """Reject parameters outside the fault model: 0 <= lambda, rho <= 1, finite offsets."""
    for name in ("sensor_gain", "actuator_gain"):
        value = getattr(fault, name)
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{name} must lie in [0, 1], got {value}")
    for name in ("sensor_offset", "actuator_offset"):
        if not math.isfinite(getattr(fault, name)):
            raise ValueError(f"{name} must be finite, got {getattr(fault, name)}")
    label_of(fault)


def _magnitudes(label: FaultLabel, torque_limit: float, draw) -> JointFault:
    """Parameters for `label`, each magnitude from draw(low, high) with a random sign where signed."""
    lam, f_b, rho, f_a, freeze = 1.0, 0.0, 1.0, 0.0, False
    if label.sensor is FaultKind.GAIN:
        lam = draw(*SENSOR_GAIN_RANGE, signed=False)
    elif label.sensor is FaultKind.OFFSET:
        f_b = draw(*SENSOR_OFFSET_RANGE_RAD, signed=True)
    elif label.sensor is FaultKind.MALFUNCTION:
        lam, freeze = 0.0, True
    if label.actuator is FaultKind.GAIN:
        rho = draw(*ACTUATOR_GAIN_RANGE, signed=False)
    elif label.actuator is FaultKind.OFFSET:
        f_a = draw(*ACTUATOR_OFFSET_RANGE_FRACTION, signed=True) * torque_limit
    elif label.actuator is FaultKind.MALFUNCTION:
        rho = 0.0
    return JointFault(lam, f_b, rho, f_a, freeze)


def sample_fault(label: FaultLabel | str, torque_limit: float, rng: np.random.Generator) -> JointFault:
    """Random severity for `label` from the documented ranges (generalization protocol)."""
    label = get_label(label) if isinstance(label, str) else label

    def draw(low: float, high: float, signed: bool) -> float:
        value = float(rng.uniform(low, high))
        return value * (1.0 if not signed or rng.random() < 0.5 else -1.0)

    return _magnitudes(label, torque_limit, draw)


def nominal_fault(label: FaultLabel | str, torque_limit: float) -> JointFault:
    """Return the fault of `label` at the fixed severity of the paper protocol's table."""
    label = get_label(label) if isinstance(label, str) else label
    nominal = {
        SENSOR_GAIN_RANGE: NOMINAL_SENSOR_GAIN,
        SENSOR_OFFSET_RANGE_RAD: NOMINAL_SENSOR_OFFSET_RAD,
        ACTUATOR_GAIN_RANGE: NOMINAL_ACTUATOR_GAIN,
        ACTUATOR_OFFSET_RANGE_FRACTION: NOMINAL_ACTUATOR_OFFSET_FRACTION,
    }
    return _magnitudes(label, torque_limit, lambda low, high, signed: nominal[(low, high)])


def fault_for(label: FaultLabel | str, torque_limit: float, **overrides: float) -> JointFault:
    """Return the nominal fault of `label` with some parameters overridden (schedules, parameters)."""
    base = nominal_fault(label, torque_limit)
    fault = JointFault(**(base.to_dict() | overrides))
    validate(fault)
    expected = get_label(label) if isinstance(label, str) else label
    if fault.label is not expected:
        raise ValueError(f"parameters {overrides} turn {expected.code} into {fault.label.code}")
    return fault


class FaultState:
    """Per-joint fault parameters as arrays, for the vectorised per-sample loop."""

    def __init__(self, num_joints: int) -> None:
        self.sensor_gain = np.ones(num_joints)
        self.sensor_offset = np.zeros(num_joints)
        self.actuator_gain = np.ones(num_joints)
        self.actuator_offset = np.zeros(num_joints)
        self.faults: list[JointFault] = [HEALTHY_JOINT] * num_joints
        self.labels: list[FaultLabel] = [HEALTHY] * num_joints
        self.class_ids = np.full(num_joints, HEALTHY.class_id, dtype=np.int8)

    def set(self, joint: int, fault: JointFault, last_reading: float = 0.0) -> None:
        """Apply `fault` to `joint` from now on; a frozen sensor holds `last_reading`."""
        validate(fault)
        offset = last_reading if fault.freeze_sensor else fault.sensor_offset
        self.sensor_gain[joint] = fault.sensor_gain
        self.sensor_offset[joint] = offset
        self.actuator_gain[joint] = fault.actuator_gain
        self.actuator_offset[joint] = fault.actuator_offset
        self.faults[joint] = fault
        self.labels[joint] = fault.label
        self.class_ids[joint] = fault.label.class_id

    def sensor_output(self, q: np.ndarray, noise: np.ndarray, resolution: float) -> np.ndarray:
        """Return what the position sensors read: y = lambda (q + n) + f_b, quantised to the encoder's resolution.

        A frozen sensor, lambda = 0, reads its last value f_b.
        """
        return np.rint((self.sensor_gain * (q + noise) + self.sensor_offset) / resolution) * resolution

    def sensor_velocity(self, v: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Return the velocity estimate, the derivative of the same faulty sensor: lambda (v + n)."""
        return self.sensor_gain * (v + noise)

    def actuator_output(self, tau_cmd: np.ndarray, torque_limit: np.ndarray) -> np.ndarray:
        """Return the torque the joints receive: rho tau_cmd + f_a, saturated at the drive's limit."""
        tau = self.actuator_gain * tau_cmd + self.actuator_offset
        return np.minimum(np.maximum(tau, -torque_limit, out=tau), torque_limit, out=tau)
