"""What the monitor concludes about one joint at one hop (plain data, no ROS).

The node turns verdicts into /fault_label (fault_monitor/ros/fault_label.py); replay and the
dashboards read them back from there.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from fault_monitor.labels import FaultKind, FaultLabel


class Level(IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


class State(str, Enum):
    CLASSIFIED = "classified"            # a label from a complete window, confident
    LOW_CONFIDENCE = "low_confidence"    # classified, but below the confidence threshold
    SENSOR_ONLY = "sensor_only"          # no /joint_commands: the sensor side alone is diagnosed
    INSUFFICIENT_DATA = "insufficient_data"  # buffer not yet full, or refilling after a gap
    NO_REFERENCE = "no_reference"        # /joint_commands absent and the model needs it: no claims
    STALE = "stale"                      # no data within the stale timeout


@dataclass(frozen=True)
class JointVerdict:
    joint: str
    state: State
    label: FaultLabel | None            # the current (debounced) label
    raw_label: FaultLabel | None        # this window's own prediction
    confidence: float                   # probability of raw_label
    probabilities: tuple[float, ...]    # p_F1 .. p_F10 of this window (empty if none)
    since_ns: int                       # stamp at which the current label began
    window_start_ns: int
    window_end_ns: int                  # sensor time of the window's last sample
    latency_ms: float                   # last sample's arrival -> verdict
    ambiguous_with: tuple[FaultLabel, ...] = ()   # labels the physics cannot tell from `label` here
    latched: bool = False               # an offset seen at its onset, invisible since (tracker.py)
    held_by: str = ""                   # the joint whose fault holds a new fault back (tracker.py) ...
    held_because: str = ""              # ... and why, e.g. "had a sensor malfunction"

    @property
    def level(self) -> Level:
        if self.state is State.STALE:
            return Level.STALE
        if self.label is None or self.state not in (State.CLASSIFIED, State.SENSOR_ONLY):
            return Level.WARN
        if self.state is State.SENSOR_ONLY:
            return Level.ERROR if self.label.sensor is not FaultKind.HEALTHY else Level.WARN
        return Level.ERROR if self.label.is_fault else Level.OK

    @property
    def message(self) -> str:
        if self.state is State.STALE:
            return "stale: no data"
        if self.state is State.NO_REFERENCE:
            return "no reference: /joint_commands absent, no fault claims"
        if self.state is State.INSUFFICIENT_DATA:
            return "insufficient data: window not full"
        if self.label is None:
            return "no label yet"
        if self.state is State.SENSOR_ONLY:
            return sensor_only_text(self.label)
        text = self.label.text
        if self.latched:
            text += f" (latched at its onset; invisible since on {self.joint})"
        elif self.ambiguous_with:
            others = ", ".join(label.code for label in self.ambiguous_with)
            text += f" ({others} indistinguishable on {self.joint})"
        if self.held_by and self.raw_label is not None:
            text += f" ({self.raw_label.code} held: {self.held_by} {self.held_because})"
        if self.state is State.LOW_CONFIDENCE:
            return f"{text} (low confidence {self.confidence:.2f})"
        return text


def sensor_only_text(label: FaultLabel) -> str:
    """Return what can and cannot be said without /joint_commands."""
    side = "sensor healthy" if label.sensor is FaultKind.HEALTHY else f"sensor {label.sensor.value}"
    return f"{side}; actuator not assessed (no /joint_commands)"
