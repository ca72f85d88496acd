"""`record`: record topics of the live ROS graph into an MCAP bag in rosbag2's format.

    record                                  # the project's topics into fault_monitor_<time>.mcap
    record -o run.mcap /joint_states /fault_label
    record --all -o everything.mcap --duration 60

Subscriptions are raw (the CDR bytes are written as they arrive, nothing is decoded).
Each topic's type comes from the graph; a topic with no publisher yet is picked up when
one appears. The subscription adapts to the publishers' offers as rosbag2 does (reliable
only if every publisher is, transient local only if every publisher is) and the offers
are stored with the channel, so `ros2 bag play` offers them again. Log time is the
receive time on the node's clock.
Ctrl-C (SIGINT), SIGTERM or the end of --duration: the messages already received are
written (the recorder keeps reading until 50 ms pass without a message, at most
--drain-seconds: with a publisher still sending, the bag ends up to that long after the
stop), then the bag is closed and complete. SIGKILL: the file stays
readable up to its last chunk; chunks close every --chunk-seconds (default 1 s), also
when messages stop coming.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fault_monitor.bag import BagError, BagWriter
from fault_monitor.ros.msg_types import MessageTypeError, message_class
from fault_monitor.ros.run import run_node

DEFAULT_TOPICS = ("/joint_states", "/joint_commands", "/fault_truth", "/fault_label", "/diagnostics")
DISCOVERY_PERIOD_S = 0.5
HISTORY_DEPTH = 1000  # 1 s of a 1 kHz topic buffered if the recorder falls behind
DRAIN_S = 1.0         # room to write a full history's backlog after Ctrl-C


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command line (everything before --ros-args); works without ROS for --help."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    parser = argparse.ArgumentParser(prog="record", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="ROS arguments (remapping, parameters) follow --ros-args.")
    parser.add_argument("topics", nargs="*", help=f"absolute topic names (default: {' '.join(DEFAULT_TOPICS)})")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic of the graph")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="bag file (default: fault_monitor_<date>-<time>.mcap here)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.add_argument("--chunk-seconds", type=float, default=1.0,
                        help="close a chunk after this many seconds: what a SIGKILL can lose (default 1)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--drain-seconds", type=float, default=DRAIN_S,
                        help=f"after the stop, keep writing what arrives for at most this long (default {DRAIN_S:g})")
    parser.add_argument("--compression-level", type=int, default=3, help="zstd level 1..22 (default 3)")
    parsed = parser.parse_args(args)
    if parsed.all and parsed.topics:
        parser.error("give topics or --all, not both")
    bad = [t for t in parsed.topics if not t.startswith("/") or len(t) < 2]
    if bad:
        parser.error(f"topic names must be absolute (start with /): {' '.join(bad)}")
    if not parsed.chunk_seconds > 0:
        parser.error("--chunk-seconds must be > 0")
    if parsed.duration is not None and not parsed.duration > 0:
        parser.error("--duration must be > 0")
    if not (math.isfinite(parsed.drain_seconds) and parsed.drain_seconds >= 0):
        parser.error("--drain-seconds must be finite and >= 0")
    if not 1 <= parsed.compression_level <= 22:
        parser.error("--compression-level must lie in 1..22")
    if parsed.output is None:
        parsed.output = Path(time.strftime("fault_monitor_%Y_%m_%d-%H_%M_%S.mcap"))
    return parsed


def subscription_qos(offers: list):
    """rosbag2's adaptation: the strictest request every publisher's offer satisfies."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class TopicRecording:
    """One recorded topic: its raw subscription's callback writes the bytes to the bag."""

    def __init__(self, node: Node, bag: BagWriter, name: str, type_name: str) -> None:
        self.name, self.type_name, self.bag, self.clock = name, type_name, bag, node.get_clock()

    def on_message(self, data: bytes) -> None:
        self.bag.write_raw(self.name, self.type_name, data, self.clock.now().nanoseconds)


class Recorder(Node):
    """Discovers the wanted topics (None: all) and records each through a raw subscription."""

    def __init__(self, bag: BagWriter, topics: list[str] | None, chunk_seconds: float, **node_kwargs) -> None:
        super().__init__("record", **node_kwargs)
        self.bag = bag
        self.topics = topics
        self.recordings: dict[str, TopicRecording] = {}
        self._warned: set[str] = set()
        wanted = "every topic" if topics is None else " ".join(topics)
        self.get_logger().info(f"recording {wanted} into {bag.path}")
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)
        self.create_timer(chunk_seconds, self.flush)
        self.discover()

    def warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warn(text)

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.recordings or (self.topics is not None and name not in self.topics):
                continue
            if len(types) > 1:
                self.warn_once(name, f"{name} carries several types {types}: recording {types[0]}")
            try:
                cls = message_class(types[0])
            except MessageTypeError:
                self.warn_once(name, f"{name}: type {types[0]} is not installed here; not recorded")
                continue
            offers = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
            if not offers:
                continue  # known only from subscribers: wait for a publisher and its offer
            try:
                self.bag.add_topic(name, types[0], offers)
            except BagError as exc:
                self.warn_once(name, f"{name}: not recorded ({exc})")
                continue
            recording = TopicRecording(self, self.bag, name, types[0])
            self.create_subscription(cls, name, recording.on_message, subscription_qos(offers), raw=True)
            self.recordings[name] = recording
            # The publisher count explains a latched topic's sample count: one per publisher.
            publishers = f"{len(offers)} publisher{'s' if len(offers) > 1 else ''}"
            self.get_logger().info(f"subscribed to {name} ({types[0]}, {publishers})")

    def flush(self) -> None:
        self.bag.flush()


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        bag = BagWriter(args.output, chunk_duration_s=args.chunk_seconds, compression_level=args.compression_level,
                        overwrite=args.overwrite, custom_data={"recorder": "fault_monitor record"})
    except BagError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 2
    deadline = None if args.duration is None else time.monotonic() + args.duration

    def stop(node: Recorder) -> None:
        # run_node ignores further signals from here on: a second Ctrl-C cannot cut this short.
        bag.close()
        counts = ", ".join(f"{t} {bag.count(t)}" for t in bag.topics) or "no topic seen"
        print(f"record: wrote {bag.message_count} messages to {args.output} ({counts})", file=sys.stderr)

    code = run_node("record", lambda: Recorder(bag, None if args.all else (args.topics or list(DEFAULT_TOPICS)),
                                               args.chunk_seconds),
                    argv, finished=lambda node: deadline is not None and time.monotonic() >= deadline, on_stop=stop,
                    drain_s=args.drain_seconds)
    if code and not bag.message_count:  # could not start: leave no empty file behind
        bag.close()
        bag.path.unlink(missing_ok=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
