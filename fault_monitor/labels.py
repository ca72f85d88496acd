"""The label set F1..F10: the one definition every part of the project uses.

It is an API (bags' /fault_truth, /fault_label, the model's outputs): change it only
through an issue. `class_id` is the number in the code (F6 -> 6); the model's output
index is `class_id - 1`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class FaultKind(str, Enum):
    """What is wrong with one component (sensor or actuator) of a joint."""

    HEALTHY = "healthy"
    GAIN = "gain"              # 0 < lambda < 1 (sensor) or 0 < rho < 1 (actuator)
    OFFSET = "offset"          # f_b != 0 (sensor) or f_a != 0 (actuator)
    MALFUNCTION = "malfunction"  # lambda = 0 or rho = 0


@dataclass(frozen=True)
class FaultLabel:
    code: str            # "F1" .. "F10"
    name: str            # "sensor_gain", ...
    sensor: FaultKind
    actuator: FaultKind

    @property
    def class_id(self) -> int:
        return int(self.code[1:])

    @property
    def index(self) -> int:
        """Position in LABELS and in the classifier's output vector."""
        return self.class_id - 1

    @property
    def is_fault(self) -> bool:
        return self.sensor is not FaultKind.HEALTHY or self.actuator is not FaultKind.HEALTHY

    @property
    def text(self) -> str:
        """Human form used in messages, e.g. 'F6 actuator_offset'."""
        return f"{self.code} {self.name}"


_H, _G, _O, _M = FaultKind.HEALTHY, FaultKind.GAIN, FaultKind.OFFSET, FaultKind.MALFUNCTION

LABELS: tuple[FaultLabel, ...] = (
    FaultLabel("F1", "sensor_gain", _G, _H),
    FaultLabel("F2", "sensor_offset", _O, _H),
    FaultLabel("F3", "sensor_malfunction", _M, _H),
    FaultLabel("F4", "actuator_gain", _H, _G),
    FaultLabel("F5", "mixed_gain", _G, _G),
    FaultLabel("F6", "actuator_offset", _H, _O),
    FaultLabel("F7", "actuator_malfunction", _H, _M),
    FaultLabel("F8", "mixed_offset", _O, _O),
    FaultLabel("F9", "mixed_sensor_gain_actuator_offset", _G, _O),
    FaultLabel("F10", "healthy", _H, _H),
)
NUM_CLASSES = len(LABELS)
MAX_ALPHA = 4.0     # the operating point weighs the classes by their prior to at most this power

HEALTHY = LABELS[-1]
FAULTS = tuple(label for label in LABELS if label.is_fault)
CODES = tuple(label.code for label in LABELS)

_BY_KEY = {label.code.lower(): label for label in LABELS} | {label.name: label for label in LABELS}


def alpha_refusal(flag: str, alpha: float | None) -> str:
    """Return why `alpha` cannot be a power of the prior ("" when it can, or when None: the model's own).

    The one check behind every command line's --alpha (evaluate, replay, the benches).
    """
    if alpha is None or 0.0 <= alpha <= MAX_ALPHA:   # NaN fails the comparison
        return ""
    return f"{flag} must lie in [0, {MAX_ALPHA:g}], got {alpha}"


class UnknownLabelError(ValueError):
    pass


def get_label(key: str | int) -> FaultLabel:
    """Look a label up by code ('F6', 'f6'), name ('actuator_offset') or class_id (6)."""
    if isinstance(key, int) and not isinstance(key, bool):
        if 1 <= key <= NUM_CLASSES:
            return LABELS[key - 1]
    elif isinstance(key, str) and key.strip().lower() in _BY_KEY:
        return _BY_KEY[key.strip().lower()]
    raise UnknownLabelError(
        f"unknown fault label {key!r}; expected one of {', '.join(CODES)} or a name such as 'actuator_offset'")


def label_for_kinds(sensor: FaultKind, actuator: FaultKind) -> FaultLabel:
    """Return the label of a (sensor, actuator) combination; raises if the set has none for it."""
    for label in LABELS:
        if label.sensor is sensor and label.actuator is actuator:
            return label
    raise UnknownLabelError(f"no label in F1..F10 for sensor {sensor.value} with actuator {actuator.value}")


def label_set_signature() -> list[str]:
    """Return what a model file records to prove it was trained on this label set."""
    return [label.text for label in LABELS]


def markdown_table() -> str:
    """Return the README's table, generated from LABELS so the two cannot drift apart."""
    sensor = {_H: "λ = 1, f_b = 0", _G: "0 < λ < 1", _O: "f_b ≠ 0", _M: "λ = 0"}
    actuator = {_H: "ρ = 1, f_a = 0", _G: "0 < ρ < 1", _O: "f_a ≠ 0", _M: "ρ = 0"}
    rows = ["| label | name | sensor | actuator |", "|---|---|---|---|"]
    for label in LABELS:
        s = "healthy" if label.sensor is _H and label.is_fault else sensor[label.sensor]
        a = "healthy" if label.actuator is _H and label.is_fault else actuator[label.actuator]
        rows.append(f"| {label.code} | {label.name} | {s} | {a} |")
    return "\n".join(rows)
