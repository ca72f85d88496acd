"""What one replay is asked to do: the options shared by the CLI, the fleet tasks, tools and tests.

`ReplayOptions` is plain, picklable data (a fleet sends it to Ray workers or child
processes). Joint names: the monitor diagnoses the MODEL's joints (`monitored`, in the
model's order); a bag may name them otherwise, and `--joint-map BAG:=MONITORED` says how.
The pipeline is then given the bag's names in the model's order (it maps model joints by
position), and verdicts are named back with the monitored names for every report.
"""

from __future__ import annotations

import math
from pathlib import Path
from dataclasses import dataclass, field

from fault_monitor.labels import alpha_refusal

STATES, COMMANDS, TRUTH = "/joint_states", "/joint_commands", "/fault_truth"
LABEL_TOPIC, DIAGNOSTICS_TOPIC = "/fault_label", "/diagnostics"
STREAM_OF_TOPIC = {STATES: "joint_states", COMMANDS: "joint_commands"}
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
MAX_PAYLOAD_KG = 100.0


class UsageError(ValueError):
    """A request replay cannot carry out; the message says what to change."""


def parse_map(pairs: list[str], what: str) -> dict[str, str]:
    """['from:=to', ...] -> {from: to}; a malformed pair or a repeated FROM is a UsageError."""
    out: dict[str, str] = {}
    for pair in pairs:
        source, sep, target = pair.partition(":=")
        if not sep or not source or not target:
            raise UsageError(f"--{what}-map {pair!r}: expected FROM:=TO")
        if source in out and out[source] != target:
            raise UsageError(f"--{what}-map {source}: mapped twice ({out[source]}, {target})")
        out[source] = target
    return out


@dataclass(frozen=True)
class ReplayOptions:
    joints: tuple[str, ...] = ()                  # monitored joints, model order (empty: the model's)
    hop: int = 50
    debounce: int = 3
    confidence_threshold: float = 0.6
    threads: int = 1                              # torch threads (1: measured fastest on a shared machine)
    topic_map: dict[str, str] = field(default_factory=dict)    # bag topic -> monitor topic
    joint_map: dict[str, str] = field(default_factory=dict)    # bag joint -> monitored joint
    payload_kg: float | None = None               # None: the bag's metadata, else 0 with a note
    calibration: Path | None = None               # identified dynamics (calibrate), else the URDF's
    robot_name: str = "aubo_i3"
    timeline: bool = True                         # write the timeline PNG with the report
    alpha: float | None = None                    # operating point (None: the model's own; models/README.md)

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise UsageError(f"--threads must be >= 1, got {self.threads}")
        if alpha_refusal("--alpha", self.alpha):
            raise UsageError(alpha_refusal("--alpha", self.alpha))
        if self.payload_kg is not None and not (math.isfinite(self.payload_kg) and
                                                0.0 <= self.payload_kg <= MAX_PAYLOAD_KG):
            raise UsageError(f"--payload must be a finite mass in 0..{MAX_PAYLOAD_KG:g} kg, got {self.payload_kg}")
        targets = list(self.joint_map.values())
        doubled = sorted({t for t in targets if targets.count(t) > 1})
        if doubled:
            raise UsageError(f"--joint-map: several bag joints map to {', '.join(doubled)}")

    def monitored(self, model_joints: list[str] | tuple[str, ...]) -> tuple[str, ...]:
        return tuple(self.joints) or tuple(model_joints)

    def bag_names(self, monitored: tuple[str, ...]) -> tuple[str, ...]:
        """Return the bag's name of each monitored joint (the pipeline's joints)."""
        inverse = {target: source for source, target in self.joint_map.items()}
        return tuple(inverse.get(name, name) for name in monitored)

    def monitor_topic(self, bag_topic: str) -> str:
        return self.topic_map.get(bag_topic, bag_topic)
