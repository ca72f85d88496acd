"""What the monitor concludes about one joint at one hop (plain data, no ROS).

The node turns verdicts into /fault_label (fault_label_msg.py); replay and the
dashboards read them back from there.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from fault_monitor.labels import FaultLabel


class Level(IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


class State(str, Enum):
    CLASSIFIED = "classified"            # a label from a complete window, confident
    LOW_CONFIDENCE = "low_confidence"    # classified, but below the confidence threshold
    INSUFFICIENT_DATA = "insufficient_data"  # buffer not yet full, or refilling after a gap
    NO_REFERENCE = "no_reference"        # /joint_commands absent: no claim about faults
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

    @property
    def level(self) -> Level:
        if self.state is State.STALE:
            return Level.STALE
        if self.state is not State.CLASSIFIED or self.label is None:
            return Level.WARN
        return Level.ERROR if self.label.is_fault else Level.OK

    @property
    def message(self) -> str:
        if self.state is State.STALE:
            return "stale: no data"
        if self.state is State.NO_REFERENCE:
            return "no reference: /joint_commands absent, no fault claims"
        if self.state is State.INSUFFICIENT_DATA:
            return "insufficient data: window not full"
        text = self.label.text if self.label is not None else "no label yet"
        if self.state is State.LOW_CONFIDENCE:
            return f"{text} (low confidence {self.confidence:.2f})"
        return text
