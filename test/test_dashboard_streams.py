"""Topic selection, stamp-aligned decimation, QoS matching and raw forwarding (no spinning)."""

import math

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.topic_endpoint_info import TopicEndpointInfo
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from fault_monitor.dashboards.ros_topics import counters_status, resolve_type, subscription_qos
from fault_monitor.dashboards.streams import (DEFAULT_TOPICS, KNOWN_TYPES, NEVER_DECIMATED, Decimator, StreamPlan,
                                              StreamPlanError, TopicSource, has_leading_header, header_stamp_ns)
from fault_monitor.ros.stamps import to_time
from fault_monitor.ros.msg_types import message_definition

MS = 1_000_000
T0 = 1_797_000_000 * 1_000_000_000


def joint_state_cdr(stamp_ns: int, position: float = 0.0) -> bytes:
    msg = JointState(name=["a"], position=[position], effort=[0.0])
    msg.header.stamp = to_time(stamp_ns)
    return serialize_message(msg)


def test_header_stamp_is_read_from_real_cdr_without_decoding():
    assert header_stamp_ns(joint_state_cdr(T0 + 123 * MS + 7)) == T0 + 123 * MS + 7
    assert header_stamp_ns(b"\x00\x01\x00") is None                 # truncated
    assert header_stamp_ns(b"\x00\x09" + bytes(10)) is None         # not a CDR encapsulation


def test_leading_header_is_found_in_the_installed_definitions():
    assert has_leading_header(message_definition("sensor_msgs/msg/JointState"))
    assert has_leading_header(message_definition("diagnostic_msgs/msg/DiagnosticArray"))
    assert not has_leading_header(message_definition("std_msgs/msg/String"))


def test_decimation_keeps_the_same_samples_on_both_streams():
    states, commands = Decimator.for_rate(100.0), Decimator.for_rate(100.0)
    stamps = [T0 + k * MS for k in range(1000)]
    kept_states = [s for s in stamps if states.accept(s)]
    kept_commands = [s for s in stamps if commands.accept(s)]
    assert len(kept_states) == 100 and kept_states == kept_commands
    assert all(b - a == 10 * MS for a, b in zip(kept_states, kept_states[1:]))
    assert states.passed == 100 and states.dropped == 900


def test_decimation_restarts_when_time_goes_backwards_and_skips_gaps_without_bursts():
    d = Decimator.for_rate(100.0)
    assert d.accept(T0) and not d.accept(T0 + 5 * MS)
    assert d.accept(T0 + 500 * MS) and not d.accept(T0 + 501 * MS)   # after a gap: one, not a burst
    assert d.accept(T0 - 60_000 * MS)                                 # a restarted simulation
    with pytest.raises(ValueError):
        Decimator.for_rate(0.0)


def test_stream_plan_normalises_and_refuses_to_thin_labels():
    plan = StreamPlan.build(["fault_label", "/joint_states", "/joint_states"], ["joint_states"], 100.0)
    assert plan.topics == ("/fault_label", "/joint_states") and plan.decimated == ("/joint_states",)
    assert plan.decimator_for("/joint_states") is not None and plan.decimator_for("/fault_label") is None
    assert StreamPlan.build(list(DEFAULT_TOPICS), ["/joint_states"], 0.0).decimator_for("/joint_states") is None
    for protected in NEVER_DECIMATED:
        with pytest.raises(StreamPlanError, match="never decimated"):
            StreamPlan.build(list(DEFAULT_TOPICS), [protected], 100.0)


@pytest.mark.parametrize("topics, decimated, rate, expected", [
    ([], [], 0.0, "at least one topic"),
    (["/joint states"], [], 0.0, "no spaces"),
    (["/joint_states"], ["/joint_commands"], 100.0, "not among the forwarded topics"),
    (["/joint_states"], [], -1.0, ">= 0"),
    (["/joint_states"], [], math.nan, ">= 0"),
])
def test_stream_plan_errors_say_what_is_wrong(topics, decimated, rate, expected):
    with pytest.raises(StreamPlanError, match=expected):
        StreamPlan.build(topics, decimated, rate)


def publisher(reliability, durability):
    return TopicEndpointInfo(qos_profile=QoSProfile(depth=1, reliability=reliability, durability=durability))


def test_subscription_qos_is_compatible_with_every_publisher():
    assert subscription_qos([]) is None
    latched = subscription_qos([publisher(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)])
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL and latched.reliability == ReliabilityPolicy.RELIABLE
    mixed = subscription_qos([publisher(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
                              publisher(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)])
    assert mixed.durability == DurabilityPolicy.VOLATILE and mixed.reliability == ReliabilityPolicy.BEST_EFFORT
    telemetry = subscription_qos([publisher(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)], best_effort=True)
    assert telemetry.reliability == ReliabilityPolicy.BEST_EFFORT and telemetry.depth == 100


def test_topic_type_comes_from_the_graph_then_from_the_project():
    assert resolve_type("/joint_states", None, KNOWN_TYPES) == ("sensor_msgs/msg/JointState", None)
    assert resolve_type("/other", ["std_msgs/msg/String"], KNOWN_TYPES) == ("std_msgs/msg/String", None)
    assert resolve_type("/other", None, KNOWN_TYPES) == (None, None)
    name, warning = resolve_type("/x", ["std_msgs/msg/String", "std_msgs/msg/Int32"], KNOWN_TYPES)
    assert name == "std_msgs/msg/String" and "several types" in warning


def batches(*parts: list[tuple[bytes, int]]):
    """Return a take_all that returns these batches in turn, then nothing."""
    queue = list(parts)
    return lambda: queue.pop(0) if queue else []


def test_source_passes_raw_bytes_with_their_receive_times_and_decimates_on_header_time():
    messages = [joint_state_cdr(T0 + k * MS, k) for k in range(50)]
    received = [10**9 + 7 * k for k in range(50)]
    source = TopicSource(batches(list(zip(messages[:30], received[:30])), list(zip(messages[30:], received[30:]))),
                         Decimator.for_rate(100.0), stamped=True)
    taken = source.take() + source.take() + source.take()
    assert source.received == 50
    assert [payload for _, payload in taken] == messages[::10]  # the very bytes rclpy delivered
    assert [t for t, _ in taken] == received[::10]              # stamped with rmw's receive time


def test_source_without_header_decimates_on_receive_time_from_rmw_or_else_the_clock():
    data = serialize_message(String(data="x"))
    times = [1, 4 * MS, 11 * MS, 12 * MS, 25 * MS]
    source = TopicSource(batches([(data, t) for t in times]), Decimator.for_rate(100.0), stamped=False)
    assert [t for t, _ in source.take()] == [1, 11 * MS, 25 * MS]
    clock = iter(times)   # an rmw that gives no receive time (0): the bridge's clock instead
    source = TopicSource(batches([(data, 0)] * 5), Decimator.for_rate(100.0), stamped=False, clock=lambda: next(clock))
    assert [t for t, _ in source.take()] == [1, 11 * MS, 25 * MS]


def test_counters_status_warns_while_problems_grow():
    from fault_monitor.ros.fault_label import status_values
    from fault_monitor.ros.stamps import level_int

    first = counters_status("dashboard_bridge: clients", {"clients": 2, "problems": 0}, {}, ("problems",), "2 clients")
    assert level_int(first.level) == 0 and first.message == "2 clients"
    grew = counters_status("dashboard_bridge: clients", {"clients": 2, "problems": 3}, {"problems": 0},
                           ("problems",), "2 clients")
    assert level_int(grew.level) == 1 and "problems increased" in grew.message
    assert status_values(grew) == {"clients": "2", "problems": "3"}
