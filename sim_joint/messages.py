"""ROS messages of the simulator's streams: used by the live node and by generate_bags."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState

from fault_monitor.ros.fault_label import TruthEntry, fault_truth_message

from fault_monitor.ros.stamps import to_time
from sim_joint.faults import FaultState


def joint_state(names: list[str], stamp_ns: int, position: np.ndarray, velocity: np.ndarray,
                effort: np.ndarray, frame_id: str = "") -> JointState:
    msg = JointState()
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = names
    msg.position = position.tolist()
    msg.velocity = velocity.tolist()
    msg.effort = effort.tolist()
    return msg


def truth_entries(names: list[str], faults: FaultState, since_ns: list[int]) -> list[TruthEntry]:
    return [TruthEntry(joint=name, label=faults.labels[j], sensor_gain=float(faults.sensor_gain[j]),
                       sensor_offset=float(faults.sensor_offset[j]), actuator_gain=float(faults.actuator_gain[j]),
                       actuator_offset=float(faults.actuator_offset[j]), since_ns=since_ns[j])
            for j, name in enumerate(names)]


def truth_message(names: list[str], faults: FaultState, since_ns: list[int], robot: str, stamp_ns: int):
    return fault_truth_message(truth_entries(names, faults, since_ns), robot, stamp_ns)


class TruthTracker:
    """sim_joint's /fault_truth rule, shared by the live node and generate_bags.

    A message whenever a joint's label changes (its `since` becomes that stamp) and every `period`
    samples; `force` also sends one (a new severity of the same label).
    """

    def __init__(self, names: list[str], robot: str, period_samples: int, epoch_ns: int = 0) -> None:
        self.names = names
        self.robot = robot
        self.period = period_samples
        self.since_ns = [epoch_ns] * len(names)
        self._labels: list = [None] * len(names)

    def update(self, faults: FaultState, k: int, stamp_ns: int, force: bool = False):
        labels = list(faults.labels)
        changed = labels != self._labels
        for j, label in enumerate(labels):
            if label is not self._labels[j]:
                self.since_ns[j] = stamp_ns
        self._labels = labels
        if changed or force or k % self.period == 0:
            return truth_message(self.names, faults, self.since_ns, self.robot, stamp_ns)
        return None
