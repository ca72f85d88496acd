"""InputReliability: when the monitor subscribes an input best effort, without spinning."""

import pytest
from rclpy.qos import QoSPolicyKind, ReliabilityPolicy

from fault_monitor.ros.input_reliability import InputReliability
from fault_monitor.ros.qos import JOINT_INPUT_QOS

RELIABILITY = QoSPolicyKind.RELIABILITY.value
DURABILITY = QoSPolicyKind.DURABILITY.value


def test_auto_starts_reliable_and_turns_best_effort_once_for_a_best_effort_publisher():
    r = InputReliability("auto")
    assert r.qos is JOINT_INPUT_QOS and r.describe() == "reliable" and r.problem() == ""
    assert r.on_incompatible(RELIABILITY, 1) and r.resubscribe_due
    assert r.qos.reliability == ReliabilityPolicy.BEST_EFFORT and r.qos.depth == JOINT_INPUT_QOS.depth
    assert not r.on_incompatible(RELIABILITY, 2), "a second publisher changes nothing more"
    r.resubscribed()
    assert not r.resubscribe_due and r.incompatible_publishers == 0 and r.problem() == ""
    assert r.describe().startswith("best effort (a publisher offers only best effort")


def test_another_incompatible_policy_is_counted_and_named_but_changes_nothing():
    r = InputReliability("auto")
    assert not r.on_incompatible(DURABILITY, 1)
    assert not r.resubscribe_due and r.qos is JOINT_INPUT_QOS
    assert r.problem() == "1 publisher(s) with an incompatible durability QoS policy"


def test_reliable_never_turns_best_effort_and_says_why_nothing_arrives():
    r = InputReliability("reliable")
    assert not r.on_incompatible(RELIABILITY, 2)
    assert r.qos is JOINT_INPUT_QOS and not r.resubscribe_due
    assert r.problem() == ("2 publisher(s) offer only best effort, which a reliable subscription cannot receive "
                           "(input_reliability 'auto' would subscribe best effort)")


def test_best_effort_asks_for_best_effort_from_the_start():
    r = InputReliability("best_effort")
    assert r.qos.reliability == ReliabilityPolicy.BEST_EFFORT
    assert r.describe() == "best effort (input_reliability best_effort)"


def test_an_unknown_mode_is_refused_by_name():
    with pytest.raises(ValueError, match="input_reliability must be one of auto, reliable, best_effort, got 'x'"):
        InputReliability("x")
