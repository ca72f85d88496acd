"""What every bag reader hands out: messages, channel descriptions and the report of what was read and lost.

The MCAP reader, the rosbags-backed sqlite3 and ROS 1 readers and the rosbag2 directory
reader all yield `BagMessage`s (ROS 2 CDR bytes), describe their topics with `ChannelInfo`
and fill one `ReadReport`; warnings and damage also go to the logger
`fault_monitor.bag.reader`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

from fault_monitor.bag import rosbag2
from fault_monitor.bag.errors import BagError

logger = logging.getLogger("fault_monitor.bag.reader")


@dataclass(frozen=True)
class Damage:
    """A stretch of the file that could not be used."""

    offset: int   # byte offset in the file where it starts
    length: int   # bytes lost (0: the file just ends there)
    what: str


@dataclass
class ChannelInfo:
    """A channel (topic) of the bag and whether this installation can decode it."""

    id: int
    topic: str
    type_name: str
    message_encoding: str
    schema_encoding: str
    qos: list[dict]              # offered QoS profiles, rosbag2 mappings (fault_monitor.bag.rosbag2)
    type_hash: str
    decodable: bool
    reason: str = ""             # why not decodable


class BagMessage(NamedTuple):
    """One message as stored: raw ROS 2 CDR bytes plus where and when."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    offset: int                  # file offset of the record (or of the chunk holding it); 0 where unknown

    def decode(self):
        """Return the rclpy message (BagError if the bytes do not decode as type_name)."""
        from fault_monitor.bag.decode import decode_checked

        msg, reason = decode_checked(self.data, self.type_name)
        if msg is None:
            raise BagError(f"{self.topic} message at offset {self.offset}: cannot decode as {self.type_name} "
                           f"({reason})")
        return msg


@dataclass
class ReadReport:
    """What reading a bag gave, skipped and lost (filled while iterating, final at the end)."""

    path: str
    file_size: int = 0
    profile: str = ""
    library: str = ""
    storage: str = "mcap"                  # mcap, sqlite3, ros1, or rosbag2 directory: "<plugin> directory"
    complete: bool = False                 # the whole bag was found and read without damage
    finished: bool = False                 # the reader reached the end of what it could read
    messages: dict[str, int] = field(default_factory=dict)   # yielded, per topic
    skipped: dict[str, int] = field(default_factory=dict)    # not decodable here, per topic
    lost: dict[str, int] = field(default_factory=dict)       # known lost to damage, per topic
    non_monotonic: int = 0                 # yielded messages with a log time before their predecessor's
    damage: list[Damage] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # metadata records by name (last wins)
    start_ns: int | None = None            # log time range of the yielded messages
    end_ns: int | None = None
    _last_log_ns: int = field(default=-1, repr=False, compare=False)

    @property
    def message_count(self) -> int:
        return sum(self.messages.values())

    @property
    def bytes_lost(self) -> int:
        return sum(d.length for d in self.damage)

    @property
    def error(self) -> str | None:
        return self.damage[0].what if self.damage else None

    @property
    def ok(self) -> bool:
        return self.complete and not self.damage and not self.skipped

    # -- filled by the readers ---------------------------------------------------------
    def count_message(self, topic: str, log_time: int) -> None:
        """Count a message handed out: per-topic count, log time range, log times running backwards."""
        self.messages[topic] = self.messages.get(topic, 0) + 1
        if log_time < self._last_log_ns:
            self.non_monotonic += 1
        self._last_log_ns = log_time
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time

    def count(self, kind: str, topic: str, n: int = 1) -> None:
        """Add n to `skipped` or `lost` for a topic."""
        counts = getattr(self, kind)
        counts[topic] = counts.get(topic, 0) + n

    def warn(self, text: str) -> None:
        text = f"{self.path}: {text}"
        self.warnings.append(text)
        logger.warning(text)

    def add_damage(self, offset: int, length: int, what: str) -> None:
        self.damage.append(Damage(offset, length, what))
        logger.warning("%s: byte %d: %s", self.path, offset, what)

    def rosbag2_metadata(self) -> dict | None:
        """Return the bag's rosbag2 BagMetadata (from its `rosbag2` metadata record), if it has one."""
        record = self.metadata.get(rosbag2.METADATA_NAME)
        if not record or rosbag2.METADATA_KEY not in record:
            return None
        return rosbag2.parse_serialized_metadata(record[rosbag2.METADATA_KEY])

    def describe(self) -> str:
        span = "" if self.start_ns is None else f", {(self.end_ns - self.start_ns) / 1e9:.3f} s of log time"
        lines = [f"{self.path}: {self.file_size} bytes, {'complete' if self.complete else 'INCOMPLETE'}, "
                 f"{self.message_count} messages read{span}"]
        for topic in sorted(set(self.messages) | set(self.skipped) | set(self.lost)):
            parts = [f"{self.messages.get(topic, 0)} read"]
            if self.skipped.get(topic):
                parts.append(f"{self.skipped[topic]} skipped")
            if self.lost.get(topic):
                parts.append(f"{self.lost[topic]} lost")
            lines.append(f"  {topic}: {', '.join(parts)}")
        if self.non_monotonic:
            lines.append(f"  {self.non_monotonic} messages with a log time earlier than the one before")
        for d in self.damage:
            lines.append(f"  damage at byte {d.offset} ({d.length} bytes lost): {d.what}")
        lines.extend(f"  warning: {w}" for w in self.warnings)
        return "\n".join(lines)


def combined_report(path: str, storage: str, parts: Iterable[tuple[str, ReadReport]],
                    missing: Iterable[Damage] = (), warnings: Iterable[str] = ()) -> ReadReport:
    """Combine the reports of a bag made of several files (a rosbag2 directory) into one.

    Counts are summed, each part's damage is named by its file, and it is complete only when
    every part is and none is missing.
    """
    out = ReadReport(path=path, storage=storage, complete=True, finished=True)
    out.warnings.extend(warnings)
    out.damage.extend(missing)
    out.complete = not out.damage
    for name, part in parts:
        out.file_size += part.file_size
        out.profile, out.library = out.profile or part.profile, out.library or part.library
        out.complete = out.complete and part.complete
        out.finished = out.finished and part.finished
        for kind in ("messages", "skipped", "lost"):
            for topic, n in getattr(part, kind).items():
                out.count(kind, topic, n)
        out.non_monotonic += part.non_monotonic
        out.damage.extend(Damage(d.offset, d.length, f"{name}: {d.what}") for d in part.damage)
        out.warnings.extend(part.warnings)
        out.metadata.update(part.metadata)
        if part.start_ns is not None:
            out.start_ns = part.start_ns if out.start_ns is None else min(out.start_ns, part.start_ns)
            out.end_ns = part.end_ns if out.end_ns is None else max(out.end_ns, part.end_ns)
    return out
