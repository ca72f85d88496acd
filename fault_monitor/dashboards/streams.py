"""Which ROS topics the dashboards stream, and how the 1 kHz ones are thinned (no ROS).

Decimation keeps the first message of every period of HEADER time (floor(stamp / period)
changes). /joint_states and /joint_commands carry identical stamps per sample, so both
keep the same samples and a dashboard can still pair reference with sensor (position
error = reference - sensor) after decimation; thinning each topic by its own arrival time
would keep different samples on each and break the pairing. Messages without a leading
std_msgs/Header fall back to their receive time.

Labels are never thinned: /fault_label, /diagnostics and /fault_truth carry state changes
that a dashboard must not miss, so `StreamPlan` refuses to decimate them.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

FAULT_LABEL = "/fault_label"
DIAGNOSTICS = "/diagnostics"
FAULT_TRUTH = "/fault_truth"
JOINT_STATES = "/joint_states"
JOINT_COMMANDS = "/joint_commands"

DEFAULT_TOPICS = (FAULT_LABEL, DIAGNOSTICS, JOINT_STATES, JOINT_COMMANDS, FAULT_TRUTH)
HIGH_RATE_TOPICS = (JOINT_STATES, JOINT_COMMANDS)
NEVER_DECIMATED = (FAULT_LABEL, DIAGNOSTICS, FAULT_TRUTH)
# Types of the project's topics, known before any publisher is discovered (the ROS graph
# wins once it shows the topic).
KNOWN_TYPES = {
    FAULT_LABEL: "diagnostic_msgs/msg/DiagnosticArray",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    FAULT_TRUTH: "diagnostic_msgs/msg/DiagnosticArray",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    JOINT_COMMANDS: "sensor_msgs/msg/JointState",
}

# CDR: a 4-byte encapsulation header, then the message; a leading Header starts with
# builtin_interfaces/Time (int32 sec, uint32 nanosec), little- or big-endian per the header.
_STAMP_LE = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")
_CDR_LE = (0x00, 0x01)
_CDR_BE = (0x00, 0x00)


class StreamPlanError(ValueError):
    pass


def header_stamp_ns(cdr: bytes) -> int | None:
    """Header stamp of a CDR-serialised message whose first field is std_msgs/Header."""
    if len(cdr) < 12:
        return None
    kind = (cdr[0], cdr[1])
    if kind == _CDR_LE:
        sec, nanosec = _STAMP_LE.unpack_from(cdr, 4)
    elif kind == _CDR_BE:
        sec, nanosec = _STAMP_BE.unpack_from(cdr, 4)
    else:
        return None
    return sec * 1_000_000_000 + nanosec


def has_leading_header(definition: str) -> bool:
    """Whether a ros2msg definition's first field is a std_msgs/Header."""
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            return line.split()[0] in ("std_msgs/Header", "Header", "std_msgs/msg/Header")
    return False


class Decimator:
    """Passes the first message of every `period_ns` of stamp time.

    A stamp that goes backwards (a restarted simulation, a looping bag) starts over rather
    than silencing the topic until time catches up.
    """

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"decimation period must be > 0 ns, got {period_ns}")
        self.period_ns = int(period_ns)
        self._last_bucket: int | None = None
        self.passed = 0
        self.dropped = 0

    @classmethod
    def for_rate(cls, rate_hz: float) -> "Decimator":
        if not rate_hz > 0:
            raise ValueError(f"decimation rate must be > 0 Hz, got {rate_hz}")
        return cls(int(round(1e9 / rate_hz)))

    def accept(self, stamp_ns: int) -> bool:
        bucket = stamp_ns // self.period_ns
        if self._last_bucket is not None and bucket == self._last_bucket:
            self.dropped += 1
            return False
        self._last_bucket = bucket
        self.passed += 1
        return True


class TopicSource:
    """One forwarded topic as the bridge's server pulls it.

    `take()` returns the raw messages that arrived since the last call as [(receive time ns,
    CDR bytes)], the very bytes rclpy delivered, thinned on header time if asked (on receive
    time for messages without a header). `take_all()` gives them as [(CDR bytes, receive time
    ns or 0)] (ros_topics.RawReader.take_all).
    """

    def __init__(self, take_all: Callable[[], list[tuple[bytes, int]]], decimator: Decimator | None, stamped: bool,
                 clock: Callable[[], int] = time.time_ns) -> None:
        self.take_all = take_all
        self.decimator = decimator
        self.stamped = stamped
        self.clock = clock
        self.received = 0

    def take(self) -> list[tuple[int, bytes]]:
        batch = self.take_all()
        self.received += len(batch)
        out = []
        for data, received_ns in batch:
            now = received_ns or self.clock()
            if self.decimator is not None:
                stamp = header_stamp_ns(data) if self.stamped else None
                if not self.decimator.accept(now if stamp is None else stamp):
                    continue
            out.append((now, data))
        return out


def normalize_topic(name: str) -> str:
    name = name.strip()
    if not name or any(c.isspace() for c in name):
        raise StreamPlanError(f"topic {name!r}: a ROS topic name has no spaces and is not empty")
    return name if name.startswith("/") else "/" + name


@dataclass(frozen=True)
class StreamPlan:
    """The topics a dashboard forwards and which of them are decimated, validated."""

    topics: tuple[str, ...]
    decimated: tuple[str, ...] = ()
    decimate_hz: float = 0.0       # 0: forward every message

    @classmethod
    def build(cls, topics: list[str] | tuple[str, ...], decimated: list[str] | tuple[str, ...],
              decimate_hz: float) -> "StreamPlan":
        """Normalise and check; StreamPlanError says which value is wrong and why."""
        if not topics:
            raise StreamPlanError("topics: name at least one topic to forward")
        names = tuple(dict.fromkeys(normalize_topic(t) for t in topics))
        thinned = tuple(dict.fromkeys(normalize_topic(t) for t in decimated))
        if not isinstance(decimate_hz, (int, float)) or isinstance(decimate_hz, bool) or decimate_hz < 0 \
                or decimate_hz != decimate_hz:
            raise StreamPlanError(f"decimate_hz: must be >= 0 (0 forwards every message), got {decimate_hz!r}")
        protected = [t for t in thinned if t in NEVER_DECIMATED]
        if protected:
            raise StreamPlanError(f"decimate_topics: {', '.join(protected)} is never decimated (labels, truth and "
                                  "diagnostics must reach the dashboard unchanged)")
        strangers = [t for t in thinned if t not in names]
        if strangers:
            raise StreamPlanError(f"decimate_topics: {', '.join(strangers)} is not among the forwarded topics "
                                  f"({', '.join(names)})")
        return cls(names, thinned, float(decimate_hz))

    def decimator_for(self, topic: str) -> Decimator | None:
        if self.decimate_hz > 0 and topic in self.decimated:
            return Decimator.for_rate(self.decimate_hz)
        return None
