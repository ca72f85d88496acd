"""ROS plumbing shared by the dashboards: topic types, subscription QoS, raw forwarding.

Both dashboards subscribe only while someone watches (a Foxglove client subscribed, a
page open), so without viewers they cost the robot nothing. A subscription is made once
the topic has a publisher, with the publishers' QoS: RELIABLE only if every publisher is,
TRANSIENT_LOCAL only if every publisher is (so /fault_truth's latched message arrives),
which is the one combination compatible with all of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from fault_monitor.dashboards.streams import Decimator, header_stamp_ns

DEFAULT_DEPTH = 100


def subscription_qos(publishers: Iterable[object], depth: int = DEFAULT_DEPTH,
                     best_effort: bool = False) -> QoSProfile | None:
    """QoS compatible with every publisher (rclpy TopicEndpointInfo); None if there is none.

    `best_effort` for 1 kHz telemetry: a reliable publisher serves a best-effort reader
    without acknowledgements, so a viewer adds less work to sim_joint or the robot driver
    (a sample lost on the way to a plot does not matter; labels are never read this way)."""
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


class TopicForwarder:
    """Hands each raw (CDR) message of one topic on, decimated on its header stamp if asked.

    `forward(channel_id, receive_time_ns, cdr)` is the server's publish; `stamped` says the
    message begins with a std_msgs/Header (else decimation uses the receive time).
    """

    def __init__(self, forward: Callable[[int, int, bytes], None], channel_id: int, decimator: Decimator | None,
                 stamped: bool, clock: Callable[[], int] = time.time_ns) -> None:
        self.forward = forward
        self.channel_id = channel_id
        self.decimator = decimator
        self.stamped = stamped
        self.clock = clock
        self.received = 0

    def on_message(self, data: bytes) -> None:
        self.received += 1
        now = self.clock()
        if self.decimator is not None:
            stamp = header_stamp_ns(data) if self.stamped else None
            if not self.decimator.accept(now if stamp is None else stamp):
                return
        self.forward(self.channel_id, now, data)


def counters_status(name: str, counters: dict[str, int | float | str], previous: dict[str, int | float | str],
                    warn_on: tuple[str, ...], message: str):
    """diagnostic_updater-style status of a dashboard's counters: WARN while a `warn_on`
    counter (problems, drops) grew since the last report, OK otherwise."""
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
