"""`dashboard`: the live status page of the fault monitor, on http://127.0.0.1:<port>/ (default 8080).

A tile per joint (label, level colour, confidence, since when), live charts of the chosen
joint's confidence and of its fused signal (Eq. 12 with the shipped model's coefficients,
thinned to fused_rate_hz), and the log of label changes, updated over a WebSocket from
/fault_label, /joint_states and /joint_commands. One page, no external assets.
    dashboard --ros-args -p port:=8080
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fault_monitor.dashboards.access import ACCESS_PARAMETERS, AccessPolicy
from fault_monitor.dashboards.incidents import COUNTERS as INCIDENT_COUNTERS
from fault_monitor.dashboards.status_page_server import StatusPageServer
from fault_monitor.dashboards.ros_topics import NICENESS, RawReader, ServingNode, run_dashboard, subscription_qos
from fault_monitor.dashboards.live_status import LiveStatus, load_fusion
from fault_monitor.dashboards.streams import StreamPlanError, normalize_topic
from fault_monitor.ros.run import StartupError
from fault_monitor.ros.params import ParamSpec, in_range, non_negative, positive


def _topic(value: object) -> str | None:
    try:
        normalize_topic(str(value))
    except StreamPlanError as exc:
        return str(exc)
    return None


# The page charts fused_rate_hz of the 1 kHz streams and takes their newest messages at that rate:
# a short queue is enough, and the older samples never cost a Python call.
STREAM_DEPTH = 8

PARAMETERS = [
    ParamSpec("port", 8080, "TCP port on 127.0.0.1 (0: any free port, logged)", in_range(0, 65535), read_only=True),
    ParamSpec("label_topic", "/fault_label", "the monitor's labels", _topic, read_only=True),
    ParamSpec("states_topic", "/joint_states", "sensor position and measured torque", _topic, read_only=True),
    ParamSpec("commands_topic", "/joint_commands", "reference position", _topic, read_only=True),
    ParamSpec("fused_rate_hz", 50.0, "samples per second of the fused-signal chart", in_range(0.1, 1000.0),
              read_only=True),
    ParamSpec("update_rate_hz", 10.0, "how often the page is updated", in_range(0.5, 100.0), read_only=True),
    ParamSpec("model_info", "", "model metadata with the fusion coefficients (empty: the shipped "
              "models/dcnn.json, or Fusion() defaults before a model exists)", read_only=True),
    ParamSpec("history", 200, "label changes kept for the log", in_range(1, 100_000), read_only=True),
    *ACCESS_PARAMETERS,
    ParamSpec("discovery_period", 0.5, "seconds between checks for publishers and open pages", positive,
              read_only=True),
    NICENESS,
    ParamSpec("diagnostics_period", 1.0, "seconds between the page's own status on /diagnostics (viewers, "
              "bad client messages; 0: none)", non_negative, read_only=True),
]


class DashboardNode(ServingNode):
    """Feeds LiveStatus from ROS and serves it; the 1 kHz streams only while a page is open."""

    def __init__(self) -> None:
        super().__init__("dashboard", PARAMETERS)
        values = self.values
        try:
            fusion, fusion_joints, source = load_fusion(str(values["model_info"]) or None)
        except (FileNotFoundError, ValueError) as exc:
            raise StartupError(str(exc)) from None
        self.live = LiveStatus(fusion, fusion_joints, source, float(values["fused_rate_hz"]),
                               history=int(values["history"]))
        self.label_topic = normalize_topic(str(values["label_topic"]))
        self.stream_topics = (normalize_topic(str(values["states_topic"])),
                              normalize_topic(str(values["commands_topic"])))
        policy = AccessPolicy(values["allowed_hosts"], (), int(values["max_connections"]))
        self.page = StatusPageServer(self.live, int(values["port"]), self.get_logger(), policy=policy,
                                     update_period_s=1.0 / float(values["update_rate_hz"]),
                                     sample_period_s=1.0 / float(values["fused_rate_hz"]),
                                     incident_period_s=float(values["incident_summary_period"]))
        self._label_subscription = None
        self._readers: dict[str, RawReader] = {}
        self.serve(self.page)
        self.get_logger().info(f"status page on http://127.0.0.1:{self.page.port}/ (fusion: {source})")

    def _on_discovery(self) -> None:
        if self._label_subscription is None:
            qos = subscription_qos(self.get_publishers_info_by_topic(self.label_topic), depth=10)
            if qos is not None:
                self._label_subscription = self.create_subscription(DiagnosticArray, self.label_topic,
                                                                    self.live.on_fault_label, qos)
                self.get_logger().info(f"subscribed to {self.label_topic}")
        viewers = self.page.client_count()
        if viewers and len(self._readers) < len(self.stream_topics):
            for topic in self.stream_topics:
                qos = subscription_qos(self.get_publishers_info_by_topic(topic), depth=STREAM_DEPTH, best_effort=True)
                if qos is not None and topic not in self._readers:
                    self._readers[topic] = self.streams.subscribe(JointState, topic, qos)
            if len(self._readers) == len(self.stream_topics):
                states, commands = (self._readers[t] for t in self.stream_topics)
                self.page.attach_streams(states.take_all, commands.take_all)
        elif not viewers and self._readers:
            self.page.detach_streams()
            for reader in self._readers.values():
                self.streams.unsubscribe(reader)  # rclpy defers it while the loop is taking from it
            self._readers.clear()

    def _on_diagnostics(self) -> None:
        sampler = self.live.sampler
        counters = self.page.counters() | {
            "port": self.page.port, "label_messages": self.live.label_messages, "fused_unusable": sampler.unusable,
            "fused_problem": sampler.problem or "", "fusion": self.live.fusion_info["source"]}
        warn_on = ("problems", "fused_unusable", "sampling_errors", "update_errors", *INCIDENT_COUNTERS)
        self.report("page", counters, warn_on, f"{counters['viewers']} viewer(s) on http://127.0.0.1:{self.page.port}/")


def main(argv: list[str] | None = None) -> int:
    return run_dashboard("dashboard", __doc__, PARAMETERS, DashboardNode, argv)


if __name__ == "__main__":
    sys.exit(main())
