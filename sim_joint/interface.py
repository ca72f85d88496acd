"""sim_joint's ROS interface as data: topic names, their QoS and the node's parameter table.

Kept out of sim_joint/node.py so that tools writing bags or docs (generate_bags, the
parameter-table writer) use the same offers and defaults without importing the node.
rclpy.qos needs no ROS context.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from fault_monitor.ros.params import ParamSpec, in_range, non_negative
from sim_joint.robot import HOME, JOINT_NAMES, MAX_PAYLOAD_KG
from sim_joint.trajectory import DEFAULT_AMPLITUDE, DEFAULT_FREQUENCY, DEFAULT_PHASE

STATES_TOPIC = "joint_states"
COMMANDS_TOPIC = "joint_commands"
TRUTH_TOPIC = "fault_truth"
# Reliable 1 kHz streams, 0.1 s deep; the truth is latched (transient local) for late joiners.
STREAM_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
TRUTH_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
FAULT_PREFIX = "fault."


@dataclass(frozen=True)
class PerJoint:
    """A list of finite numbers, one per joint (empty: the default)."""

    count: int

    @property
    def constraints(self) -> str:
        return f"{self.count} finite values (one per joint), or empty"

    def __call__(self, value: object) -> str | None:
        values = list(value)  # type: ignore[arg-type]
        if not values:
            return None
        if len(values) != self.count:
            return f"needs {self.count} values (one per joint), got {len(values)}"
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            return f"needs finite values, got {values}"
        return None


_joint_values = PerJoint(len(JOINT_NAMES))

PARAMETERS = [
    ParamSpec("robot_name", "aubo_i3", "hardware_id written into /fault_truth", read_only=True),
    ParamSpec("speed", 1.0, "simulated seconds per wall-clock second (>1: faster than real time)",
              in_range(0.01, 100.0)),
    ParamSpec("duration", 0.0, "stop after this many simulated seconds (0: run until stopped); a value below "
              "the time already simulated stops the node at once", non_negative),
    ParamSpec("schedule", "", "YAML fault schedule (see sim_joint/schedule.py); empty: none", read_only=True),
    ParamSpec("seed", 0, "noise seed", in_range(0, 2**32 - 1), read_only=True),
    ParamSpec("payload_kg", 0.0, "payload at the flange (kg)", in_range(0.0, MAX_PAYLOAD_KG), read_only=True),
    ParamSpec("noise_scale", 1.0, "multiplies every measurement-noise standard deviation", in_range(0.0, 100.0),
              read_only=True),
    ParamSpec("amplitude", list(DEFAULT_AMPLITUDE), "reference amplitude per joint (rad)", _joint_values, True),
    ParamSpec("frequency", list(DEFAULT_FREQUENCY), "reference frequency per joint (Hz)", _joint_values, True),
    ParamSpec("phase", list(DEFAULT_PHASE), "reference phase per joint (rad)", _joint_values, True),
    ParamSpec("offset", [float(x) for x in HOME], "reference offset per joint (rad)", _joint_values, True),
    ParamSpec("truth_period", 1.0, "seconds (simulated) between periodic /fault_truth messages",
              in_range(0.001, 3600.0)),
    ParamSpec("use_sim_time", False, "standard ROS parameter, accepted and ignored: sim_joint is the clock (its "
              "stamps are its own simulated time, 1 ms per sample) and never reads /clock"),
] + [ParamSpec(f"{FAULT_PREFIX}{name}", "", f"inject on {name}: a label (F1..F10, or a name) with optional "
               "overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals", None) for name in JOINT_NAMES]
