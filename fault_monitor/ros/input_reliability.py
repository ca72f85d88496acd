"""How the monitor subscribes an input stream when its publisher offers less than reliable delivery.

The monitor asks for reliable delivery (qos.JOINT_INPUT_QOS). DDS never matches a reliable
reader with a best-effort writer, such as a driver that publishes /joint_states with
SensorDataQoS: the monitor would receive nothing and stay STALE, "no messages". With
`input_reliability` "auto" (the default) it does what rosbag2 and `record` do instead: at the
requested-incompatible-QoS event for reliability it subscribes that stream again, best effort,
which every publisher serves; samples lost on the way then count as gaps on /diagnostics. It
stays best effort: a reliable publisher serves a best-effort reader too. "reliable" keeps the
reliable request and says on /diagnostics why nothing arrives; "best_effort" asks for best
effort from the start. A plain class, so that the node only wires it and tests need no spinning.
"""

from __future__ import annotations

from rclpy.qos import QoSPolicyKind, QoSProfile, ReliabilityPolicy

from fault_monitor.ros.qos import JOINT_INPUT_QOS

RELIABILITY_MODES = ("auto", "reliable", "best_effort")


def reliability_mode_problem(value: object) -> str | None:
    """Return why `value` is not an input_reliability mode (None when it is one)."""
    return None if value in RELIABILITY_MODES else f"must be one of {', '.join(RELIABILITY_MODES)}, got {value!r}"


class InputReliability:
    """One input stream's requested reliability, and the publishers that could not serve it."""

    def __init__(self, mode: str = "auto") -> None:
        problem = reliability_mode_problem(mode)
        if problem:
            raise ValueError(f"input_reliability {problem}")
        self.mode = mode
        self.best_effort = mode == "best_effort"
        self.incompatible_publishers = 0   # the middleware's running count of publishers it could not match
        self.incompatible_policy = QoSPolicyKind.RELIABILITY   # the policy of the latest such publisher
        self.resubscribe_due = False       # the node re-creates the subscription on its next timer tick

    @property
    def qos(self) -> QoSProfile:
        if not self.best_effort:
            return JOINT_INPUT_QOS
        return QoSProfile(depth=JOINT_INPUT_QOS.depth, reliability=ReliabilityPolicy.BEST_EFFORT)

    def on_incompatible(self, policy: int, total_count: int) -> bool:
        """Take a requested-incompatible-QoS event; return True when it makes this stream best effort."""
        self.incompatible_publishers = max(self.incompatible_publishers, int(total_count))
        self.incompatible_policy = QoSPolicyKind(int(policy))
        if self.incompatible_policy != QoSPolicyKind.RELIABILITY or self.mode != "auto" or self.best_effort:
            return False
        self.best_effort = self.resubscribe_due = True
        return True

    def resubscribed(self) -> None:
        """Note that the node subscribed the stream again with `qos`."""
        self.resubscribe_due = False
        self.incompatible_publishers = 0   # counted anew by the new subscription

    def describe(self) -> str:
        if not self.best_effort:
            return "reliable"
        if self.mode == "best_effort":
            return "best effort (input_reliability best_effort)"
        return "best effort (a publisher offers only best effort; samples lost on the way count as gaps)"

    def problem(self) -> str:
        """Why nothing may arrive: publishers that the requested QoS cannot match ('' when none)."""
        if not self.incompatible_publishers:
            return ""
        if self.incompatible_policy != QoSPolicyKind.RELIABILITY:
            return (f"{self.incompatible_publishers} publisher(s) with an incompatible "
                    f"{self.incompatible_policy.name.lower()} QoS policy")
        hint = " (input_reliability 'auto' would subscribe best effort)" if self.mode == "reliable" else ""
        return (f"{self.incompatible_publishers} publisher(s) offer only best effort, which a reliable "
                f"subscription cannot receive{hint}")
