"""`dashboard_bridge`: ROS topics live to Foxglove / Lichtblick over the Foxglove WebSocket protocol.

Serves ws://127.0.0.1:<port> (default 8765) to clients offering foxglove.websocket.v1
(Lichtblick, older Foxglove) or foxglove.sdk.v1 (current Foxglove, through foxglove-sdk).
Every forwarded topic is advertised with its ros2msg schema and streamed as the CDR bytes
rclpy received, never decoded and re-encoded. Telemetry (/joint_states, /joint_commands)
is read best-effort and can be thinned for plots (decimate_hz); /fault_label,
/diagnostics and /fault_truth are read as published and never thinned.
    dashboard_bridge --ros-args -p decimate_hz:=100.0
"""

from __future__ import annotations

import sys

from fault_monitor.dashboards.access import ACCESS_PARAMETERS, VIEWER_ORIGINS, AccessPolicy, string_list
from fault_monitor.dashboards.foxglove_server import DEFAULT_CLIENT_BUFFER, FoxgloveServer
from fault_monitor.dashboards.incidents import COUNTERS as INCIDENT_COUNTERS
from fault_monitor.dashboards.ros_topics import (NICENESS, RawReader, ServingNode, resolve_type, run_dashboard,
                                                 subscription_qos)
from fault_monitor.dashboards.streams import (DEFAULT_TOPICS, HIGH_RATE_TOPICS, KNOWN_TYPES, StreamPlan,
                                              StreamPlanError, TopicSource, has_leading_header)
from fault_monitor.ros.msg_types import MessageTypeError, message_class, message_definition
from fault_monitor.ros.run import StartupError
from fault_monitor.ros.params import ParamSpec, in_range, non_negative, positive


_topic_list = string_list("topic names")
# Messages a topic's reader holds until the server's loop takes them (every 20 ms): a second of a
# 1 kHz stream, as the loop runs niced and a busy machine can hold it off for a while (with 100,
# bench_dashboards at a load average of 9 counted reader_overflows).
READER_DEPTH = 1000

PARAMETERS = [
    ParamSpec("port", 8765, "TCP port on 127.0.0.1 (0: any free port, logged)", in_range(0, 65535), read_only=True),
    ParamSpec("topics", list(DEFAULT_TOPICS), "topics to forward", _topic_list, read_only=True),
    ParamSpec("decimate_topics", list(HIGH_RATE_TOPICS), "telemetry topics: read best-effort and thinned to "
              "decimate_hz (never /fault_label, /diagnostics, /fault_truth)", _topic_list, read_only=True),
    ParamSpec("decimate_hz", 0.0, "at most this many messages per second of header time on each of "
              "decimate_topics (0: forward every message)", non_negative, read_only=True),
    ParamSpec("allowed_origins", list(VIEWER_ORIGINS), "origins of web pages besides those of allowed_hosts that "
              "may connect (the Foxglove and Lichtblick web apps; file:// is what their desktop apps send). A "
              "browser's request from any other page gets 403; requests without Origin (no browser) are served",
              string_list("origins such as https://app.foxglove.dev"), read_only=True),
    *ACCESS_PARAMETERS,
    ParamSpec("serve_sdk_clients", True, "serve foxglove.sdk.v1 clients through foxglove-sdk (false: this node "
              "serves them itself, same wire protocol)", read_only=True),
    ParamSpec("server_name", "fault_monitor", "name shown by Foxglove", read_only=True),
    ParamSpec("discovery_period", 0.5, "seconds between checks of the ROS graph (new topics, publishers, "
              "viewers)", positive, read_only=True),
    ParamSpec("max_client_buffer_mb", DEFAULT_CLIENT_BUFFER / 2**20, "MiB queued for one client before its "
              "messages are dropped", positive, read_only=True),
    NICENESS,
    ParamSpec("diagnostics_period", 1.0, "seconds between the bridge's own status on /diagnostics (clients, "
              "bad client messages, drops; 0: none)", non_negative, read_only=True),
]


class DashboardBridgeNode(ServingNode):
    """Forwards the plan's topics to a FoxgloveServer, subscribing only while clients watch."""

    def __init__(self) -> None:
        super().__init__("dashboard_bridge", PARAMETERS)
        values = self.values
        try:
            self.plan = StreamPlan.build(list(values["topics"]), list(values["decimate_topics"]),
                                         float(values["decimate_hz"]))
        except StreamPlanError as exc:
            raise StartupError(str(exc)) from None
        policy = AccessPolicy(values["allowed_hosts"], values["allowed_origins"], int(values["max_connections"]))
        self.server = FoxgloveServer(str(values["server_name"]), int(values["port"]), self.get_logger(),
                                     serve_sdk=bool(values["serve_sdk_clients"]), policy=policy,
                                     max_client_buffer=int(float(values["max_client_buffer_mb"]) * 2**20),
                                     incident_period_s=float(values["incident_summary_period"]))
        self._advertised: dict[str, tuple[int, str]] = {}      # topic -> (channel id, type)
        self._readers: dict[str, RawReader] = {}
        self._past_overflows = 0    # of readers dropped since
        self._stamped: dict[str, bool] = {}
        self._warned: set[str] = set()
        self.serve(self.server)
        thinned = f"; {', '.join(self.plan.decimated)} thinned to <= {self.plan.decimate_hz:g} Hz" \
            if self.plan.decimate_hz > 0 else ""
        self.get_logger().info(f"Foxglove WebSocket on ws://127.0.0.1:{self.server.port} "
                               f"(foxglove.websocket.v1 + foxglove.sdk.v1): {', '.join(self.plan.topics)}{thinned}")

    # -- graph --------------------------------------------------------------------------
    def _on_discovery(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        demand = self.server.demand()
        for topic in self.plan.topics:
            self._refresh_channel(topic, graph.get(topic))
            self._refresh_subscription(topic, demand.get(topic, 0))

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _refresh_channel(self, topic: str, graph_types: list[str] | None) -> None:
        type_name, warning = resolve_type(topic, graph_types, KNOWN_TYPES)
        if warning:
            self._warn_once(f"types:{topic}", warning)
        current = self._advertised.get(topic)
        if type_name is None or (current is not None and current[1] == type_name):
            return
        if current is not None:
            self.get_logger().warning(f"{topic} changed type {current[1]} -> {type_name}; re-advertising")
            self._drop_subscription(topic)
            self.server.remove_channel(current[0])
            del self._advertised[topic]
        try:
            definition = message_definition(type_name)
            message_class(type_name)
        except MessageTypeError as exc:
            self._warn_once(f"schema:{topic}:{type_name}", f"not forwarding {topic}: {exc}")
            return
        channel_id = self.server.add_channel(topic, type_name, definition)
        self._advertised[topic] = (channel_id, type_name)
        self._stamped[topic] = has_leading_header(definition)

    def _refresh_subscription(self, topic: str, viewers: int) -> None:
        if topic not in self._advertised:
            return
        if viewers and topic not in self._readers:
            qos = subscription_qos(self.get_publishers_info_by_topic(topic), depth=READER_DEPTH,
                                   best_effort=topic in self.plan.decimated)
            if qos is None:
                return  # nobody publishes it yet: the QoS to match is unknown
            channel_id, type_name = self._advertised[topic]
            reader = self._readers[topic] = self.streams.subscribe(message_class(type_name), topic, qos)
            source = TopicSource(reader.take_all, self.plan.decimator_for(topic), self._stamped[topic])
            self.server.attach_source(channel_id, source.take)
            self.get_logger().info(f"subscribed to {topic} ({viewers} viewer(s); {qos.reliability.name.lower()}, "
                                   f"{qos.durability.name.lower()})")
        elif not viewers and topic in self._readers:
            self._drop_subscription(topic)
            self.get_logger().info(f"unsubscribed from {topic} (no viewers)")

    def _drop_subscription(self, topic: str) -> None:
        reader = self._readers.pop(topic, None)
        if reader is not None:
            self.server.detach_source(self._advertised[topic][0])
            self._past_overflows += reader.full_takes
            self.streams.unsubscribe(reader)  # rclpy defers it while the loop is taking from it

    def _on_diagnostics(self) -> None:
        counters = self.server.counters() | {
            "port": self.server.port, "subscribed_topics": " ".join(sorted(self._readers)),
            "reader_overflows": self._past_overflows + sum(r.full_takes for r in self._readers.values())}
        stats = self.server.stats
        warn_on = ("problems", "dropped", "reader_overflows", "forwarding_errors", *INCIDENT_COUNTERS)
        self.report("clients", counters, warn_on,
                    f"{stats.clients} Foxglove client(s) ({stats.sdk_clients} foxglove.sdk.v1)")


def main(argv: list[str] | None = None) -> int:
    return run_dashboard("dashboard_bridge", __doc__, PARAMETERS, DashboardBridgeNode, argv)


if __name__ == "__main__":
    sys.exit(main())
