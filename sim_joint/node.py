"""`sim_joint`: the simulated AUBO i3 streaming at 1000 Hz over ROS 2.

Publishes, per 1 ms sample with header stamps in simulated time (exactly 1 ms apart):
  /joint_states    sensor_msgs/JointState  position = sensor output, velocity, effort = measured torque
  /joint_commands  sensor_msgs/JointState  reference position and velocity, commanded torque (effort)
  /fault_truth     diagnostic_msgs/DiagnosticArray  injected truth per joint, on change and at 1 Hz
Faults come from a YAML schedule (parameter `schedule`) and at run time from the
`fault.<joint>` parameters, e.g.  ros2 param set /sim_joint fault.wrist1_joint F6.
The simulation runs in its own thread, paced to the wall clock by deadlines (sample k is
due at t0 + k ms / speed; a late thread catches up, so time never drifts).
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections import deque

from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fault_monitor.ros.params import declare, first_problem, handle_help, reject_reason
from fault_monitor.ros.run import StartupError, run_node
from sim_joint.faults import JointFault
from sim_joint.interface import (COMMANDS_TOPIC, FAULT_PREFIX, PARAMETERS, STATES_TOPIC, STREAM_QOS, TRUTH_QOS,
                                 TRUTH_TOPIC)
from sim_joint.messages import TruthTracker, joint_state
from sim_joint.robot import JOINT_NAMES
from sim_joint.schedule import ScheduleError, load_schedule, parse_fault_parameter
from sim_joint.simulator import ArmSimulator, NoiseConfig, SimConfig, Streams
from sim_joint.trajectory import SineTrajectory

MAX_BATCH = 50            # samples produced per wake-up when catching up
RESYNC_AFTER_S = 1.0      # a thread this far behind re-anchors its clock (and says so)


def build_config(values: dict) -> SimConfig:
    problem = first_problem(PARAMETERS, values)
    if problem:
        raise StartupError(f"parameter {problem}")
    trajectory_args = {k: tuple(float(x) for x in values[k]) for k in ("amplitude", "frequency", "phase", "offset")
                       if len(values[k])}
    try:
        trajectory = SineTrajectory(**trajectory_args)
        return SimConfig(trajectory=trajectory, payload_kg=float(values["payload_kg"]),
                         noise=NoiseConfig(scale=float(values["noise_scale"])), seed=int(values["seed"]))
    except ValueError as exc:
        raise StartupError(f"trajectory: {exc}") from None


class SimJointNode(Node):
    """Publishes the simulated arm; the simulation itself lives in ArmSimulator."""

    def __init__(self, start: bool = True, **node_kwargs) -> None:
        # node_kwargs (context, parameter_overrides, ...) go to rclpy's Node: in-process tests
        super().__init__("sim_joint", allow_undeclared_parameters=True, **node_kwargs)
        values = declare(self, PARAMETERS)
        config = build_config(values)
        schedule = []
        if values["schedule"]:
            try:
                schedule = load_schedule(values["schedule"])
            except ScheduleError as exc:
                raise StartupError(str(exc)) from None
        try:
            self.sim = ArmSimulator(config, schedule=schedule)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.robot_name = str(values["robot_name"])
        self.speed = float(values["speed"])
        self.duration_samples = samples(values["duration"])
        self.names = list(JOINT_NAMES)
        self.state_pub = self.create_publisher(JointState, STATES_TOPIC, STREAM_QOS)
        self.command_pub = self.create_publisher(JointState, COMMANDS_TOPIC, STREAM_QOS)
        self.truth_pub = self.create_publisher(DiagnosticArray, TRUTH_TOPIC, TRUTH_QOS)
        self._pending: deque[tuple[int, JointFault]] = deque()
        for j, name in enumerate(self.names):
            text = str(values[f"{FAULT_PREFIX}{name}"])
            if text:
                try:
                    self._pending.append((j, parse_fault_parameter(text, j)))
                except ScheduleError as exc:
                    raise StartupError(str(exc)) from None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.epoch_ns = (time.time_ns() // 1_000_000) * 1_000_000
        self.truth = TruthTracker(self.names, self.robot_name, max(1, samples(values["truth_period"])), self.epoch_ns)
        self.finished = threading.Event()
        self.failure: str | None = None  # why the simulation thread died, if it did
        self._stop = threading.Event()
        self.late_resyncs = 0
        self._thread = threading.Thread(target=self._run, name="sim_joint", daemon=True)
        self.get_logger().info(
            f"streaming {len(self.names)} joints at 1000 Hz (speed x{self.speed:g}), {len(schedule)} scheduled faults")
        if start:
            self.start()

    # -- parameters -------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        accepted = []
        for p in params:
            if p.name.startswith(FAULT_PREFIX):
                joint = p.name[len(FAULT_PREFIX):]
                if joint not in self.names:
                    return SetParametersResult(successful=False, reason=(
                        f"unknown joint {joint!r}; expected one of {', '.join(self.names)}"))
                try:
                    fault = parse_fault_parameter(str(p.value), self.names.index(joint)) if p.value else None
                except ScheduleError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                if fault is not None:
                    accepted.append((self.names.index(joint), fault))
                continue
            reason = reject_reason(PARAMETERS, p.name, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        for p in params:  # every value is valid: apply them (the thread reads these attributes)
            if p.name == "speed":
                self.speed = float(p.value)
            elif p.name == "duration":
                self.duration_samples = samples(p.value)
            elif p.name == "truth_period":
                self.truth.period = max(1, samples(p.value))
        self._pending.extend(accepted)
        return SetParametersResult(successful=True)

    # -- simulation thread --------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _apply_pending(self) -> bool:
        changed = False
        while self._pending:
            joint, fault = self._pending.popleft()
            self.sim.inject(joint, fault)
            changed = True
        return changed

    def _run(self) -> None:
        """Run the simulation thread: if it dies, the node stops (exit status 1) instead of serving nothing."""
        try:
            self._simulate()
        except Exception as exc:  # noqa: BLE001 - any failure ends the stream; say why and stop
            self.failure = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"simulation thread failed at sample {self.sim.k}:\n{traceback.format_exc()}")
            self.finished.set()

    def _simulate(self) -> None:
        buf = Streams(MAX_BATCH)
        anchor_wall = time.perf_counter()
        anchor_k = 0
        speed = self.speed
        while not self._stop.is_set():
            if self.speed != speed:  # re-anchor on a speed change so no burst or pause follows
                anchor_wall, anchor_k, speed = time.perf_counter(), self.sim.k, self.speed
            period = 1e-3 / speed
            due = anchor_k + int((time.perf_counter() - anchor_wall) / period) + 1 - self.sim.k
            if due <= 0:
                next_deadline = anchor_wall + (self.sim.k - anchor_k) * period
                time.sleep(max(0.0, next_deadline - time.perf_counter()))
                continue
            if due * period > RESYNC_AFTER_S:
                self.late_resyncs += 1
                self.get_logger().warn(f"simulation {due * period:.2f} s behind the wall clock; re-anchoring")
                anchor_wall, anchor_k = time.perf_counter(), self.sim.k
                due = 1
            count = min(due, MAX_BATCH)
            if self.duration_samples:
                count = min(count, self.duration_samples - self.sim.k)
            for c in range(count):
                k = self.sim.k
                injected = self._apply_pending()
                self.sim.advance(buf, c, 1)
                stamp = self.epoch_ns + k * 1_000_000
                a = buf.arrays
                self.state_pub.publish(joint_state(self.names, stamp, a["q_sensor"][c], a["v_sensor"][c],
                                                   a["tau_meas"][c]))
                self.command_pub.publish(joint_state(self.names, stamp, a["q_ref"][c], a["qd_ref"][c],
                                                     a["tau_cmd"][c]))
                truth = self.truth.update(self.sim.faults, k, stamp, force=injected)
                if truth is not None:
                    self.truth_pub.publish(truth)
            if self.duration_samples and self.sim.k >= self.duration_samples:
                self.get_logger().info(f"duration reached: {self.sim.k} samples")
                self.finished.set()
                return


def samples(seconds: object) -> int:
    """Convert simulated seconds to a count of 1 ms samples."""
    return int(round(float(seconds) * 1000))  # type: ignore[arg-type]


def main(argv: list[str] | None = None) -> int:
    handle_help("sim_joint", __doc__.split("\n\n")[0], PARAMETERS, argv)
    # A single-threaded executor: the node only serves parameters; the stream has its thread.
    return run_node("sim_joint", SimJointNode, argv, executor="single",
                    finished=lambda node: node.finished.is_set(), on_stop=lambda node: node.stop(),
                    exit_status=lambda node: 1 if node.failure else 0)


if __name__ == "__main__":
    sys.exit(main())
