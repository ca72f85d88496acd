"""`monitor`: joint fault diagnosis online, next to a real or simulated arm.

Subscribes /joint_states and /joint_commands (sensor_msgs/JointState; names are
parameters and remap as usual), runs MonitorPipeline, and publishes
  /fault_label  diagnostic_msgs/DiagnosticArray, one status per joint, every hop
                (contract: fault_monitor/ros/fault_label.py)
  /diagnostics  diagnostic_msgs/DiagnosticArray at 1 Hz, diagnostic_updater style
                ("<node>: <task>"): input rates, gaps, rejects, buffers, latency, model,
                and each joint's fault status (rqt_robot_monitor, Foxglove Diagnostics).
The node only wires parameters, subscriptions, timers and publishers; the logic lives in
fault_monitor.pipeline and fault_monitor.ros.monitor_diagnostics, tested without spinning.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import SetParametersResult
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fault_monitor.ros.fault_label import fault_label_message

from fault_monitor.ros.stamps import time_ns
from fault_monitor.model_io import ModelLoadError, default_model_path, load_model
from fault_monitor.ros.monitor_diagnostics import DiagnosticsTask
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig, torch_threads
from fault_monitor.verdict import JointVerdict
from fault_monitor.ros.run import StartupError, run_node
from fault_monitor.ros.params import (ParamSpec, declare, first_problem, handle_help, in_range, positive,
                                      reject_reason)

# Reliable, like sim_joint and ros2_control's joint_state_broadcaster; deep enough to ride
# out a scheduling hiccup at 1 kHz without the middleware dropping samples.
INPUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
DEFAULT_JOINTS = ["shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint",
                  "wrist3_joint"]


def _int_range(low: int, high: int):
    def check(value: object) -> str | None:
        ok = isinstance(value, int) and not isinstance(value, bool) and low <= value <= high
        return None if ok else f"must be an integer in [{low}, {high}], got {value!r}"
    return check


def _joint_list(value: object) -> str | None:
    names = list(value)  # type: ignore[arg-type]
    if not names or any(not n for n in names):
        return "needs at least one non-empty joint name"
    if len(set(names)) != len(names):
        return f"has duplicate names: {names}"
    return None


PARAMETERS = [
    ParamSpec("model_path", "", "classifier model (.pt with its .json beside it); empty: the shipped "
              "models/dcnn.pt", read_only=True),
    ParamSpec("joints", DEFAULT_JOINTS, "joints to monitor, in the model's coefficient order", _joint_list, True),
    ParamSpec("joint_states_topic", "joint_states", "sensor stream (position = sensor, effort = torque)",
              read_only=True),
    ParamSpec("joint_commands_topic", "joint_commands", "reference stream (position = reference)", read_only=True),
    ParamSpec("hop_ms", 50, "ms of sensor time between classifications", _int_range(1, 1000)),
    ParamSpec("debounce", 3, "consecutive agreeing confident windows before the label changes", _int_range(1, 100)),
    ParamSpec("confidence_threshold", 0.6, "below this probability a window is WARN and does not count",
              in_range(0.0, 1.0)),
    ParamSpec("stale_timeout", 0.5, "seconds without /joint_states before every joint is STALE", positive),
    ParamSpec("robot_name", "aubo_i3", "hardware_id of every status"),
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", positive, read_only=True),
    ParamSpec("executor", "events", "'events' (rclpy.experimental.EventsExecutor, measured cheaper) or 'single'",
              lambda v: None if v in ("events", "single") else f"must be 'events' or 'single', got {v!r}", True),
]
RUNTIME = {"hop_ms": "hop", "debounce": "debounce", "confidence_threshold": "confidence_threshold",
           "stale_timeout": "stale_timeout_s"}


class MonitorNode(Node):
    def __init__(self, **node_kwargs) -> None:
        super().__init__("monitor", **node_kwargs)
        values = declare(self, PARAMETERS)
        problem = first_problem(PARAMETERS, values)
        if problem:
            raise StartupError(f"parameter {problem}")
        path = values["model_path"] or str(default_model_path())
        try:
            model = load_model(path)
        except ModelLoadError as exc:
            raise StartupError(f"model: {exc}") from None
        torch_threads(1)
        config = PipelineConfig(joints=tuple(values["joints"]), hop=int(values["hop_ms"]),
                                debounce=int(values["debounce"]),
                                confidence_threshold=float(values["confidence_threshold"]),
                                stale_timeout_s=float(values["stale_timeout"]))
        try:
            self.pipeline = MonitorPipeline(model, config)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.robot_name = str(values["robot_name"])
        self.executor_kind = str(values["executor"])
        self.diagnostics_task = DiagnosticsTask(self.get_name(), self.robot_name, self.pipeline)
        self._resets_logged = 0
        self.label_pub = self.create_publisher(DiagnosticArray, "fault_label", OUTPUT_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "diagnostics", OUTPUT_QOS)
        self.create_subscription(JointState, values["joint_states_topic"], self._on_joint_states, INPUT_QOS)
        self.create_subscription(JointState, values["joint_commands_topic"], self._on_joint_commands, INPUT_QOS)
        self.stale_timer = self.create_timer(config.hop / 1000.0, self._on_stale_check)
        self.create_timer(float(values["diagnostics_period"]), self._on_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"monitoring {len(config.joints)} joints with {model.model_id} "
                               f"(N1 = {model.window}, hop {config.hop} ms, debounce {config.debounce})")

    # -- inputs ------------------------------------------------------------------------
    # Messages are queued and written in small blocks: a flush happens when a message may
    # complete a window (so no latency is added) or after 25 messages.
    def _on_joint_states(self, msg: JointState) -> None:
        if self.pipeline.enqueue("joint_states", time_ns(msg.header.stamp), msg.name, (msg.position, msg.effort),
                                 time.perf_counter_ns()):
            self._flush()

    def _on_joint_commands(self, msg: JointState) -> None:
        if self.pipeline.enqueue("joint_commands", time_ns(msg.header.stamp), msg.name, (msg.position,),
                                 time.perf_counter_ns()):
            self._flush()

    def _flush(self) -> None:
        results = self.pipeline.flush()
        if self.pipeline.time_resets > self._resets_logged:
            self._resets_logged = self.pipeline.time_resets
            self.get_logger().warn("sensor time jumped backwards (source restarted?): buffers reset")
        for stamp, verdicts in results:
            self._publish_labels(stamp, verdicts)

    def _publish_labels(self, stamp_ns: int, verdicts: list[JointVerdict]) -> None:
        arrival = self.pipeline.arrival_ns(stamp_ns)
        if arrival:  # latency up to this publish, not only to the end of inference
            latency = (time.perf_counter_ns() - arrival) / 1e6
            verdicts = [dataclasses.replace(v, latency_ms=latency) for v in verdicts]
        self.label_pub.publish(fault_label_message(verdicts, self.robot_name, stamp_ns))
        self.diagnostics_task.record(verdicts)

    # -- timers ------------------------------------------------------------------------
    def _on_stale_check(self) -> None:
        self._flush()  # a stream that stopped mid-queue still gets written
        verdicts = self.pipeline.stale_verdicts(time.perf_counter_ns())
        if verdicts is not None:
            self._publish_labels(verdicts[0].window_end_ns, verdicts)

    def _on_diagnostics(self) -> None:
        self.diagnostics_pub.publish(self.diagnostics_task.message(self.get_clock().now().nanoseconds,
                                                                   time.perf_counter_ns()))

    # -- parameters --------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            reason = reject_reason(PARAMETERS, p.name, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            if p.name in RUNTIME:
                changes[RUNTIME[p.name]] = p.value
        if changes:
            self.pipeline.config = dataclasses.replace(self.pipeline.config, **changes)
            if "hop" in changes:
                self.stale_timer.timer_period_ns = int(changes["hop"]) * 1_000_000
        return SetParametersResult(successful=True)


def main(argv: list[str] | None = None) -> int:
    handle_help("monitor", __doc__.split("\n\n")[0], PARAMETERS, argv)
    return run_node("monitor", MonitorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
