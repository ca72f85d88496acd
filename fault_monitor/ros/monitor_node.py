"""`monitor`: joint fault diagnosis online, next to a real or simulated arm.

Subscribes /joint_states and /joint_commands (sensor_msgs/JointState, raw: the CDR bytes go
to the pipeline, which decodes a hop's worth at once), runs MonitorPipeline, and publishes
  /fault_label  diagnostic_msgs/DiagnosticArray, one status per joint, every hop
                (contract: fault_monitor/ros/fault_label.py)
  /diagnostics  diagnostic_msgs/DiagnosticArray at 1 Hz, diagnostic_updater style
                ("<node>: <task>"): input rates, gaps, rejects, buffers, latency, model,
                observability and each joint's fault status.
The robot model of the residual front end is the shipped URDF, the `robot_description`
parameter (a URDF file or URDF text), or the /robot_description topic (std_msgs/String,
transient local, as robot_state_publisher sends it) once one arrives; a description that
cannot be used is refused with its reason and the model in use is kept. An input whose publisher
offers only best effort is subscribed best effort (input_reliability, ros/input_reliability.py).
The node only wires parameters, subscriptions, timers and publishers; the logic lives in
fault_monitor.pipeline and fault_monitor.ros.monitor_diagnostics, tested without spinning.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fault_monitor.model_io import ModelLoadError, default_model_path, load_model
from fault_monitor.pipeline import STREAMS, MonitorPipeline, PipelineConfig, PipelineOutput
from fault_monitor.identification import Calibration, calibrated, check_pairing
from fault_monitor.robot_model import RobotModel, RobotModelError, RobotParameters, build_robot_model
from fault_monitor.ros.fault_label import fault_label_message
from fault_monitor.ros.input_reliability import InputReliability
from fault_monitor.ros.input_stall import InputStall
from fault_monitor.ros.monitor_diagnostics import DiagnosticsTask
from fault_monitor.ros.monitor_parameters import PARAMETERS, RUNTIME
from fault_monitor.ros.qos import DIAGNOSTICS_QOS, FAULT_LABEL_QOS
from fault_monitor.ros.params import declare, first_problem, handle_help, reject_reason
from fault_monitor.ros.run import StartupError, run_node

# The stale check's period: STALE comes within stale_timeout plus this (the pipeline says it once per hop).
TICK_S = 0.01
DESCRIPTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


def robot_parameters(values: dict) -> RobotParameters:
    return RobotParameters(payload_kg=float(values["payload_kg"]), rated_payload_kg=float(values["rated_payload_kg"]),
                           friction=tuple(float(x) for x in values["friction"]),
                           armature=tuple(float(x) for x in values["armature"]))


class MonitorNode(Node):
    def __init__(self, **node_kwargs) -> None:
        super().__init__("monitor", **node_kwargs)
        values = declare(self, PARAMETERS)
        problem = first_problem(PARAMETERS, values)
        if problem:
            raise StartupError(f"parameter {problem}")
        joints = tuple(values["joints"])
        self.robot_parameters = robot_parameters(values)
        try:   # what the parameters alone decide, before the model is read: named whatever the model file
            self.robot_parameters.check(len(joints))
            self.calibration = Calibration.load(values["calibration"]) if values["calibration"] else None
        except (RobotModelError, ValueError) as exc:
            raise StartupError(str(exc)) from None
        try:
            model = load_model(values["model_path"] or str(default_model_path()))
        except ModelLoadError as exc:
            raise StartupError(f"model: {exc}") from None
        alpha = float(values["operating_point_alpha"])
        if alpha >= 0.0:    # negative: the model's own
            try:
                model.set_alpha(alpha)
            except ModelLoadError as exc:
                raise StartupError(f"operating_point_alpha {alpha:g}: {exc}") from None
        try:
            if self.calibration is not None and model.spec.kind == "residual":
                check_pairing(self.calibration, model.spec.residual, f"calibration {values['calibration']}")
            robot = self._robot(values["robot_description"] or None) if model.spec.kind == "residual" else None
            config = PipelineConfig(joints=joints, hop=int(values["hop_ms"]), debounce=int(values["debounce"]),
                                    confidence_threshold=float(values["confidence_threshold"]),
                                    stale_timeout_s=float(values["stale_timeout"]))
            self.pipeline = MonitorPipeline(model, config, robot)
        except (RobotModelError, ValueError) as exc:
            raise StartupError(str(exc)) from None
        self.robot_name = str(values["robot_name"])
        self.executor_kind = str(values["executor"])
        self.inputs = {stream: InputReliability(str(values["input_reliability"])) for stream in STREAMS}
        stall_s = float(values["input_stall_timeout"])
        self.stalls = {stream: InputStall(stall_s) for stream in STREAMS}
        self.input_topics = {stream: str(values[f"{stream}_topic"]) for stream in STREAMS}
        self.diagnostics_task = DiagnosticsTask(self.get_name(), self.robot_name, self.pipeline, robot, self.inputs,
                                                self.stalls)
        self.label_pub = self.create_publisher(DiagnosticArray, "fault_label", FAULT_LABEL_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "diagnostics", DIAGNOSTICS_QOS)
        self.input_subscriptions = {stream: self._subscribe_input(stream) for stream in STREAMS}
        self.robot_description_topic = str(values["robot_description_topic"])
        if model.spec.kind == "residual" and not values["robot_description"]:
            self.create_subscription(String, values["robot_description_topic"], self._on_robot_description,
                                     DESCRIPTION_QOS)
        self.create_service(Trigger, "~/clear_latched", self._on_clear_latched)
        self.tick_timer = self.create_timer(TICK_S, self._on_tick)
        self.create_timer(float(values["diagnostics_period"]), self._on_diagnostics)
        self.create_timer(min(1.0, stall_s / 2), self._on_stall_check)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"monitoring {len(joints)} joints with {model.model_id} (N1 = {model.window}, "
                               f"hop {config.hop} ms, debounce {config.debounce}, input {model.spec.kind}"
                               f"{', robot ' + robot.source if robot else ''})")
        if robot is not None and not robot.identified:
            self.get_logger().warn(f"calibration {robot.calibration_note}: pass -p calibration:=<calibrate's JSON>")

    # -- inputs ------------------------------------------------------------------------
    def _subscribe_input(self, stream: str):
        events = SubscriptionEventCallbacks(incompatible_qos=functools.partial(self._on_incompatible_qos, stream))
        return self.create_subscription(JointState, self.input_topics[stream],
                                        functools.partial(self._on_input, stream), self.inputs[stream].qos,
                                        event_callbacks=events, raw=True)

    def _on_input(self, stream: str, data: bytes) -> None:
        self._publish(self.pipeline.add(stream, data, time.perf_counter_ns()))

    def _on_incompatible_qos(self, stream: str, info) -> None:
        reliability = self.inputs[stream]
        if reliability.resubscribe_due:   # the subscription being replaced
            return
        if reliability.on_incompatible(info.last_policy_kind, info.total_count):
            self.get_logger().warn(f"/{self.input_topics[stream].lstrip('/')}: a publisher offers only best effort, "
                                   "which a reliable subscription cannot receive: subscribing best effort instead "
                                   "(samples lost on the way count as gaps on /diagnostics)")
        else:
            self.get_logger().warn(f"/{self.input_topics[stream].lstrip('/')}: {reliability.problem()}; nothing "
                                   "arrives from it", throttle_duration_sec=10.0)

    def _on_tick(self) -> None:
        for stream, reliability in self.inputs.items():
            if reliability.resubscribe_due:   # here, not inside the subscription's own event callback
                self._resubscribe(stream)
        self._publish(self.pipeline.tick(time.perf_counter_ns()))

    def _on_stall_check(self) -> None:
        now = time.perf_counter_ns()
        for stream, stall in self.stalls.items():
            waited_s = stall.wait_ns / 1e9
            if stall.due(self.pipeline.streams[stream].counters.messages,
                         self.input_subscriptions[stream].get_publisher_count(), now):
                self.get_logger().warn(f"/{self.input_topics[stream].lstrip('/')}: {stall.publishers} publisher(s) "
                                       f"matched but no message for {waited_s:g} s: subscribing again (a reader DDS "
                                       f"left unfed, e.g. after a restart; attempt {stall.resubscriptions})")
                self._resubscribe(stream)

    def _resubscribe(self, stream: str) -> None:
        self.destroy_subscription(self.input_subscriptions[stream])
        self.input_subscriptions[stream] = self._subscribe_input(stream)
        self.inputs[stream].resubscribed()

    def _publish(self, out: PipelineOutput) -> None:
        for event in out.events:
            self.get_logger().warn(f"{event.stream}: stamps jumped {'back' if event.kind == 'restart' else 'ahead'} "
                                   f"from sample {event.from_index} to {event.to_index} (source restarted?): "
                                   "buffers reset", throttle_duration_sec=10.0)
        for stamp, verdicts in out.hops:
            self.label_pub.publish(fault_label_message(verdicts, self.robot_name, stamp))
            self.diagnostics_task.record(verdicts)

    def _on_robot_description(self, msg: String) -> None:
        try:
            robot = self._robot(msg.data, source=f"/{self.robot_description_topic.lstrip('/')}")
        except RobotModelError as exc:
            self.diagnostics_task.robot_problem = str(exc)
            self.get_logger().error(f"/robot_description refused, keeping the model in use: {exc}")
            return
        self.pipeline.set_robot(robot)
        self.diagnostics_task.robot = robot
        self.diagnostics_task.robot_problem = ""
        self.get_logger().info("robot model from /robot_description")

    def _robot(self, description: str | None, source: str | None = None) -> RobotModel:
        robot = build_robot_model(description, tuple(self.get_parameter("joints").value), self.robot_parameters,
                                  source=source)
        return calibrated(robot, self.calibration) if self.calibration is not None else robot

    def _on_clear_latched(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        cleared = self.pipeline.clear_latches()
        response.success, response.message = True, f"cleared {cleared} latched offset label(s)"
        return response

    # -- timers ------------------------------------------------------------------------
    def _on_diagnostics(self) -> None:
        self.diagnostics_pub.publish(self.diagnostics_task.message(self.get_clock().now().nanoseconds,
                                                                   time.perf_counter_ns()))

    # -- parameters --------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            if p.name == "use_sim_time":
                continue
            reason = reject_reason(PARAMETERS, p.name, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            if p.name in RUNTIME:
                changes[RUNTIME[p.name]] = p.value
        if changes:
            self.pipeline.config = dataclasses.replace(self.pipeline.config, **changes)
            self.pipeline.tracker.debounce = self.pipeline.config.debounce
            self.pipeline.tracker.confidence_threshold = self.pipeline.config.confidence_threshold
        return SetParametersResult(successful=True)


def main(argv: list[str] | None = None) -> int:
    handle_help("monitor", __doc__.split("\n\n")[0], PARAMETERS, argv)
    return run_node("monitor", MonitorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
