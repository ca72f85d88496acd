"""ROS plumbing shared by the dashboards: topic types, subscription QoS, raw readers, status, node wiring.

Both dashboards subscribe only while someone watches (a Foxglove client subscribed, a
page open), so without viewers they cost the robot nothing. A subscription is made once
the topic has a publisher, with the publishers' QoS: RELIABLE only if every publisher is,
TRANSIENT_LOCAL only if every publisher is (so /fault_truth's latched message arrives),
which is the one combination compatible with all of them.
"""

from __future__ import annotations

from collections.abc import Iterable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from fault_monitor.dashboards.event_loop import lower_priority
from fault_monitor.ros.params import ParamSpec, declare, first_problem, handle_help, in_range
from fault_monitor.ros.run import StartupError, run_node

DEFAULT_DEPTH = 100
NICENESS = ParamSpec("niceness", 19, "CPU priority of this process, 0 (normal) .. 19 (lowest): a viewer must not slow "
                     "the monitor down", in_range(0, 19), read_only=True)


def subscription_qos(publishers: Iterable[object], depth: int = DEFAULT_DEPTH,
                     best_effort: bool = False) -> QoSProfile | None:
    """Return a QoS compatible with every publisher (rclpy TopicEndpointInfo); None if there is none.

    `best_effort` for 1 kHz telemetry: a reliable publisher serves a best-effort reader
    without acknowledgements, so a viewer adds less work to sim_joint or the robot driver
    (a sample lost on the way to a plot does not matter; labels are never read this way).
    """
    profiles = [p.qos_profile for p in publishers]
    if not profiles:
        return None
    reliable = not best_effort and all(q.reliability == ReliabilityPolicy.RELIABLE for q in profiles)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in profiles)
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def resolve_type(topic: str, graph_types: list[str] | None, known: dict[str, str]) -> tuple[str | None, str | None]:
    """(type, warning) of a topic: what the graph shows, else the project's known type."""
    if graph_types:
        if len(graph_types) > 1:
            return graph_types[0], f"{topic} is published with several types {graph_types}; using {graph_types[0]}"
        return graph_types[0], None
    return known.get(topic), None


class RawReader:
    """A raw subscription that no executor serves: `take_all` returns what arrived since the last call.

    Its queue is the subscription's KEEP_LAST depth: a reader that is not taken from in time
    loses the oldest messages, never grows (counted in `full_takes`: takes that found it full).
    """

    def __init__(self, subscription) -> None:
        self.subscription = subscription
        self.depth = max(1, int(subscription.qos_profile.depth))
        self.full_takes = 0

    def take_all(self) -> list[tuple[bytes, int]]:
        """[(CDR bytes, receive time ns)], oldest first; [] once the subscription is destroyed."""
        from rclpy.exceptions import InvalidHandle

        handle, msg_type = self.subscription.handle, self.subscription.msg_type
        out = []
        try:
            with handle:
                while len(out) < self.depth:
                    got = handle.take_message(msg_type, True)
                    if got is None:
                        break
                    out.append((got[0], int(got[1].get("received_timestamp") or 0)))
        except InvalidHandle:  # destroyed between the server's last look and now
            return out
        if len(out) >= self.depth:
            self.full_takes += 1
        return out


class StreamNode:
    """A second node, spun by no executor, for the subscriptions the servers read in batches.

    An executor callback per message of a 1 kHz stream costs more CPU than receiving the message
    does; taking the messages in batches from the servers' event loops halves what the
    dashboards cost (bench/bench_dashboards.py: cpu_bridge_%, cpu_page_%). Its name is the
    parent's with `_streams` appended.
    """

    def __init__(self, parent) -> None:
        from rclpy.node import Node

        name = f"{parent.get_name()}_streams"
        self.node = Node(name, namespace=parent.get_namespace(), context=parent.context,
                         cli_args=["--ros-args", "-r", f"__node:={name}"],  # not the parent's __node remap
                         start_parameter_services=False, enable_rosout=False)

    def subscribe(self, msg_type, topic: str, qos: QoSProfile) -> RawReader:
        return RawReader(self.node.create_subscription(msg_type, topic, _taken_not_called, qos, raw=True))

    def unsubscribe(self, reader: RawReader) -> None:
        self.node.destroy_subscription(reader.subscription)

    def destroy(self) -> None:
        self.node.destroy_node()


def _taken_not_called(_message: bytes) -> None:
    """Do nothing: rclpy requires a callback, which no executor calls (none spins the StreamNode)."""


def counters_status(name: str, counters: dict[str, int | float | str], previous: dict[str, int | float | str],
                    warn_on: tuple[str, ...], message: str):
    """Return a diagnostic_updater-style status of a dashboard's counters.

    WARN while a `warn_on` counter (problems, drops, refusals) grew since the last report, OK otherwise.
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    from fault_monitor.ros.stamps import level_byte
    from fault_monitor.verdict import Level

    grew = [k for k in warn_on if counters.get(k, 0) > previous.get(k, 0)]
    level = Level.WARN if grew else Level.OK
    text = message + (f"; {', '.join(grew)} increased" if grew else "")
    return DiagnosticStatus(level=level_byte(level), name=name, message=text, hardware_id="dashboards",
                            values=[KeyValue(key=k, value=str(v)) for k, v in counters.items()])


def publish_status(node, publisher, status) -> None:
    """One DiagnosticStatus on /diagnostics, stamped with the node's clock."""
    from diagnostic_msgs.msg import DiagnosticArray

    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(msg)


class ServingNode(Node):
    """Wire a dashboard's node: checked parameters, its server, graph discovery and its own status.

    A subclass defines `_on_discovery` and `_on_diagnostics` (which calls `report`), sets up what
    they use, then calls `serve` with its server. Its parameters include port, discovery_period,
    diagnostics_period and niceness.
    """

    def __init__(self, name: str, parameters: list[ParamSpec]) -> None:
        super().__init__(name)
        self.values = declare(self, parameters)
        problem = first_problem(parameters, self.values)
        if problem:
            raise StartupError(f"parameter {problem}")
        self._reported: dict = {}

    def serve(self, server) -> None:
        """Start `server` and the timers, discover once, then lower this process's CPU priority."""
        from diagnostic_msgs.msg import DiagnosticArray

        values = self.values
        self._server = server
        self.streams = StreamNode(self)
        try:
            server.start()
        except OSError as exc:
            raise StartupError(f"cannot listen on 127.0.0.1:{values['port']}: {exc.strerror or exc}") from None
        self.create_timer(float(values["discovery_period"]), self._on_discovery)
        if float(values["diagnostics_period"]) > 0:
            self.diagnostics_pub = self.create_publisher(DiagnosticArray, "diagnostics", 10)
            self.create_timer(float(values["diagnostics_period"]), self._on_diagnostics)
        self._on_discovery()
        lower_priority(int(values["niceness"]))  # after the servers started their threads

    def report(self, what: str, counters: dict[str, int | float | str], warn_on: tuple[str, ...],
               message: str) -> None:
        """Publish the counters as the status "<node name>: <what>" (see counters_status)."""
        status = counters_status(f"{self.get_name()}: {what}", counters, self._reported, warn_on, message)
        self._reported = counters
        publish_status(self, self.diagnostics_pub, status)

    def stop(self) -> None:
        self._server.stop()
        self.streams.destroy()


def run_dashboard(prog: str, doc: str, parameters: list[ParamSpec], factory, argv: list[str] | None) -> int:
    """Answer --help (the first paragraph of `doc`, the parameters) or run the node until a signal."""
    handle_help(prog, doc.split("\n\n")[0], parameters, argv)
    return run_node(prog, factory, argv, on_stop=lambda node: node.stop())
