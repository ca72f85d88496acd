"""`replay`: run a bag through the monitor's pipeline, offline or live.

Offline (default): reads the bag and feeds the SAME MonitorPipeline object the `monitor`
node runs, as fast as the CPU allows; writes an output MCAP with the input topics plus
/fault_label and /diagnostics, prints and writes a report (accuracy against /fault_truth,
detection delay per fault, false alarms, what the reader lost) and a PNG timeline of true
and predicted label per joint.

    replay bags/faults_a.mcap                       # -> faults_a.replay.mcap, .report.{json,md}, .timeline.png
    replay robot.mcap --topic-map /robot/joint_states:=/joint_states --joint-map j1:=shoulder_joint ...

Live (--live): publishes the bag's messages on their topics at the recorded rate times
--speed (like `ros2 bag play`), so a running `monitor` can be tested from a bag.

Exit status: 0 when anything usable was read (a damaged or truncated bag is read up to
the damage and the report says what was lost); 1 when nothing usable was read.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fault_monitor.bag import BagError, BagReader, BagWriter
from fault_monitor.bag.joint_states import decode_run, parse_layout
from fault_monitor.labels import LABELS, get_label
from fault_monitor.model_io import LoadedModel, ModelLoadError, load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.scoring import ScoreReport, Scorer

STATES, COMMANDS, TRUTH = "/joint_states", "/joint_commands", "/fault_truth"
LABEL_TOPIC, DIAGNOSTICS_TOPIC = "/fault_label", "/diagnostics"
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
BLOCK = 1000  # JointState messages per topic decoded and pushed at once


class UsageError(ValueError):
    pass


def parse_map(pairs: list[str], what: str) -> dict[str, str]:
    """['from:=to', ...] -> {from: to}."""
    out = {}
    for pair in pairs:
        source, sep, target = pair.partition(":=")
        if not sep or not source or not target:
            raise UsageError(f"--{what}-map {pair!r}: expected FROM:=TO")
        out[source] = target
    return out


@dataclass
class ReplayReport:
    bag: str
    read: dict
    input_counters: dict
    score: dict
    notes: list[str] = field(default_factory=list)
    seconds_of_data: float = 0.0
    wall_s: float = 0.0

    @property
    def speed(self) -> float:
        return self.seconds_of_data / self.wall_s if self.wall_s else float("nan")


class OfflineReplay:
    """Feeds decoded bag messages to a MonitorPipeline and collects everything it says."""

    def __init__(self, model: LoadedModel, config: PipelineConfig, joint_map: dict[str, str],
                 writer: BagWriter | None, robot: str = "aubo_i3") -> None:
        from fault_monitor.ros.monitor_diagnostics import DiagnosticsTask

        self.pipeline = MonitorPipeline(model, config, clock_ns=time.perf_counter_ns)
        self.diagnostics = DiagnosticsTask("replay", robot, self.pipeline)
        self.scorer = Scorer()
        self.joint_map = joint_map
        self.writer = writer
        self.robot = robot
        self._mapped: dict[tuple[str, ...], tuple[str, ...]] = {}
        self._pending: dict[str, list] = {STATES: [], COMMANDS: []}
        self._log_of_stamp: dict[int, int] = {}
        self._next_diagnostics_ns: int | None = None
        self.first_stamp_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.names_seen: set[tuple[str, ...]] = set()
        self.predictions = 0

    def names(self, names: tuple[str, ...]) -> tuple[str, ...]:
        mapped = self._mapped.get(names)
        if mapped is None:
            mapped = tuple(self.joint_map.get(n, n) for n in names)
            self._mapped[names] = mapped
            self.names_seen.add(mapped)
        return mapped

    def add(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self._pending[topic].append((data, log_time_ns))
        if len(self._pending[topic]) >= BLOCK:
            self.flush()

    def add_truth(self, msg) -> None:
        from fault_monitor.ros.fault_label import status_values
        from fault_monitor.ros.stamps import parse_stamp, time_ns

        stamp = time_ns(msg.header.stamp)
        for status in msg.status:
            values = status_values(status)
            code = values.get("label", "")
            if code:
                joint = self.joint_map.get(status.name, status.name)
                self.scorer.add_truth(joint, parse_stamp(values.get("since", "0")) or stamp, get_label(code))

    def _push(self, stream: str, topic: str) -> None:
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        from fault_monitor.ros.stamps import time_ns

        pending = self._pending[topic]
        self._pending[topic] = []
        datas = [d for d, _ in pending]
        logs = [t for _, t in pending]
        i = 0
        while i < len(datas):
            layout = parse_layout(datas[i])
            if layout is not None:
                block, n = decode_run(datas[i:], layout)
                if n:
                    names = self.names(block.names)
                    arrays = [block.position, block.effort] if stream == "joint_states" else [block.position]
                    if stream == "joint_states" and block.effort.shape[1] != len(names):
                        arrays = None  # no (or short) effort: the validating path counts it
                    if arrays is not None and block.position.shape[1] == len(names):
                        self.pipeline.push_block(stream, block.stamps_ns, names, arrays, 0)
                        self._remember(block.stamps_ns, logs[i:i + n])
                        i += n
                        continue
            msg = deserialize_message(datas[i], JointState)  # the general path: validated and counted
            values = (msg.position, msg.effort) if stream == "joint_states" else (msg.position,)
            self.pipeline.push_message(stream, time_ns(msg.header.stamp), self.names(tuple(msg.name)), values, 0)
            self._remember(np.array([time_ns(msg.header.stamp)]), logs[i:i + 1])
            i += 1

    def _remember(self, stamps: np.ndarray, logs: list[int]) -> None:
        if not len(stamps):
            return
        first, last = int(stamps.min()), int(stamps.max())
        self.first_stamp_ns = first if self.first_stamp_ns is None else min(self.first_stamp_ns, first)
        self.last_stamp_ns = last if self.last_stamp_ns is None else max(self.last_stamp_ns, last)
        # log time of the sample that completes each hop boundary (for the output bag)
        hop_ns = self.pipeline.config.hop * 1_000_000
        on_boundary = np.flatnonzero(stamps % hop_ns == 0)
        for k in on_boundary:
            stamp = int(stamps[k])
            self._log_of_stamp[stamp] = max(self._log_of_stamp.get(stamp, 0), logs[k])

    def flush(self) -> None:
        self._push("joint_states", STATES)
        self._push("joint_commands", COMMANDS)
        self._collect(self.pipeline.process())

    def _collect(self, results) -> None:
        from fault_monitor.ros.fault_label import fault_label_message

        for stamp, verdicts in results:
            for v in verdicts:
                self.scorer.add_prediction(v.joint, stamp, v.label)
            self.predictions += 1
            self.diagnostics.record(verdicts)
            log_time = self._log_of_stamp.pop(stamp, stamp)
            if self.writer is not None:
                self.writer.write(LABEL_TOPIC, fault_label_message(verdicts, self.robot, stamp), log_time)
                if self._next_diagnostics_ns is None:
                    self._next_diagnostics_ns = stamp
                if stamp >= self._next_diagnostics_ns:
                    self.writer.write(DIAGNOSTICS_TOPIC, self.diagnostics.message(stamp, stamp), log_time)
                    self._next_diagnostics_ns = stamp + 1_000_000_000


def plot_timeline(scorer: Scorer, joints: tuple[str, ...], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(joints), 1, figsize=(11, 1.25 * len(joints) + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    t0 = min([t for tl in scorer.truth.values() for t, _ in tl[:1]] +
             [t for p in scorer.predictions.values() for t, _ in p[:1]] or [0])
    end = max([t for p in scorer.predictions.values() for t, _ in p[-1:]] or [t0])
    for ax, joint in zip(axes, joints):
        truth = scorer.truth.get(joint, [])
        if truth:
            xs = [(t - t0) / 1e9 for t, _ in truth] + [(end - t0) / 1e9]
            ys = [lab.class_id for _, lab in truth]
            ax.step(xs, ys + ys[-1:], where="post", color="black", lw=2.5, alpha=0.35, label="truth")
        preds = scorer.predictions.get(joint, [])
        if preds:
            xs = np.array([(t - t0) / 1e9 for t, _ in preds])
            ys = np.array([lab.class_id if lab else np.nan for _, lab in preds], dtype=float)
            ax.step(xs, ys, where="post", color="tab:red", lw=1.2, label="monitor")
        ax.set_yticks(range(1, 11), [lab.code for lab in LABELS], fontsize=6)
        ax.set_ylim(0.5, 10.5)
        ax.set_ylabel(joint, fontsize=7, rotation=0, ha="right", va="center")
        ax.grid(axis="y", alpha=0.2)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time in bag (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def replay_offline(bag: Path, out: Path | None, model: LoadedModel, config: PipelineConfig,
                   topic_map: dict[str, str], joint_map: dict[str, str], timeline: bool = True,
                   ) -> tuple[ReplayReport, ScoreReport]:
    """Replay `bag`; writes `out` (MCAP) and its .report.json/.md and .timeline.png beside it."""
    from fault_monitor.ros.msg_types import message_class
    from rclpy.serialization import deserialize_message

    start = time.perf_counter()
    reader = BagReader(bag)
    writer = None
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        writer = BagWriter(out, overwrite=True, custom_data={"generator": "fault_monitor replay", "source": str(bag)})
        writer.add_topic(LABEL_TOPIC, DIAGNOSTIC_ARRAY)
        writer.add_topic(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY)
    session = OfflineReplay(model, config, joint_map, writer)
    truth_class = message_class(DIAGNOSTIC_ARRAY)
    seen: dict[str, str] = {}  # source topic -> type, as met while reading (a truncated bag has no summary)
    try:
        for m in reader:
            topic = topic_map.get(m.topic, m.topic)
            if m.topic not in seen:
                seen[m.topic] = m.type_name
                if topic in (STATES, COMMANDS) and m.type_name != JOINT_STATE:
                    raise UsageError(f"{bag}: {m.topic} is {m.type_name}, not {JOINT_STATE}")
                if writer is not None:
                    info = reader.topics().get(m.topic)
                    writer.add_topic(topic, m.type_name, (info.qos or None) if info else None)
            if writer is not None:
                writer.write_raw(topic, m.type_name, m.data, m.log_time_ns, m.publish_time_ns)
            if topic in (STATES, COMMANDS):
                session.add(topic, m.data, m.log_time_ns)
            elif topic == TRUTH and m.type_name == DIAGNOSTIC_ARRAY:
                session.add_truth(deserialize_message(m.data, truth_class))
        session.flush()
    finally:
        reader.close()
        if writer is not None:
            writer.close()
    present = {topic_map.get(t, t) for t in seen}
    listing = ", ".join(sorted(seen)) or "none"
    if STATES not in present:
        raise UsageError(f"{bag}: no sensor stream: no {STATES} was read (topics: {listing}); "
                         f"map one with --topic-map SOURCE:={STATES}")
    notes: list[str] = []
    if COMMANDS not in present:
        notes.append(f"no reference: the bag has no {COMMANDS} (topics: {listing}). Without the reference "
                     "position the monitor cannot form dSensor = sensor - reference, so it makes no fault claims: "
                     "every joint is reported WARN 'no reference'. It can still check the input stream (rates, "
                     f"gaps, bad values). Map a reference topic with --topic-map SOURCE:={COMMANDS}.")
    if TRUTH not in present:
        notes.append(f"no {TRUTH} in the bag: labels are reported but not scored")
    monitored = set(config.joints)
    if session.names_seen and not any(monitored & set(names) for names in session.names_seen):
        seen = sorted({n for names in session.names_seen for n in names})
        notes.append(f"none of the monitored joints ({', '.join(config.joints)}) appear in {STATES} (it names "
                     f"{', '.join(seen)}): map them with --joint-map BAG_NAME:=MONITORED_NAME")
    score = session.scorer.report()
    counters = {s: {"messages": c.messages, "samples": c.samples, "gaps": c.gaps, "dropped_samples": c.dropped_samples,
                    "out_of_order": c.out_of_order, "rejected": dict(c.rejected),
                    "unknown_joint_messages": c.unknown_joint_messages,
                    "missing_joint_messages": c.missing_joint_messages}
                for s, c in session.pipeline.counters.items()}
    counters["time_resets"] = session.pipeline.time_resets
    span = ((session.last_stamp_ns - session.first_stamp_ns) / 1e9 if session.first_stamp_ns is not None else 0.0)
    rr = reader.report
    report = ReplayReport(
        bag=str(bag),
        read={"complete": rr.complete, "messages": dict(rr.messages), "skipped": dict(rr.skipped),
              "lost": dict(rr.lost), "bytes_lost": rr.bytes_lost, "non_monotonic_log_times": rr.non_monotonic,
              "damage": [{"offset": d.offset, "length": d.length, "what": d.what} for d in rr.damage],
              "warnings": list(rr.warnings), "error": rr.error},
        input_counters=counters, score=score.to_dict(), notes=notes, seconds_of_data=span,
        wall_s=time.perf_counter() - start)
    if out is not None:
        base = out.with_suffix("")
        Path(f"{base}.report.json").write_text(json.dumps(report.__dict__ | {"speed_x_realtime": report.speed},
                                                          indent=2, default=str) + "\n")
        Path(f"{base}.report.md").write_text(report_text(report, score) + "\n")
        if timeline:
            plot_timeline(session.scorer, config.joints, Path(f"{base}.timeline.png"),
                          f"{bag.name}: truth (grey) and monitor label (red), {model.model_id}")
    return report, score


def report_text(report: ReplayReport, score: ScoreReport) -> str:
    lines = [f"replay of {report.bag}: {report.seconds_of_data:.1f} s of data in {report.wall_s:.1f} s "
             f"({report.speed:.0f}x real time)"]
    read = report.read
    msgs = sum(read["messages"].values())
    state = "complete" if read["complete"] else "INCOMPLETE"
    lines.append(f"read {msgs} messages, bag {state}" + (f", {read['bytes_lost']} bytes lost" if read["bytes_lost"]
                                                         else ""))
    for d in read["damage"]:
        lines.append(f"  damage at byte {d['offset']}: {d['what']} ({d['length']} bytes)")
    for topic, n in read["lost"].items():
        if n:
            lines.append(f"  lost {n} messages of {topic}")
    for topic, n in read["skipped"].items():
        if n:
            lines.append(f"  skipped {n} messages of {topic} (schema not decodable here)")
    if read["non_monotonic_log_times"]:
        lines.append(f"  {read['non_monotonic_log_times']} messages with log times running backwards")
    for stream in ("joint_states", "joint_commands"):
        c = report.input_counters[stream]
        bad = {k: v for k, v in c["rejected"].items() if v}
        extra = [f"{k} {v}" for k, v in (("gaps", c["gaps"]), ("out of order", c["out_of_order"])) if v]
        if bad or extra:
            lines.append(f"  {stream}: " + ", ".join(extra + [f"rejected {k} {v}" for k, v in bad.items()]))
    if report.input_counters.get("time_resets"):
        lines.append(f"  time jumped backwards {report.input_counters['time_resets']} time(s): buffers reset")
    lines += [f"note: {n}" for n in report.notes]
    lines.append("")
    lines.append(score.text())
    return "\n".join(lines)


def wait_for_subscribers(node, publishers: dict, timeout_s: float) -> bool:
    """Until every publisher is matched by a subscriber (messages sent before that are lost on
    volatile topics), at most timeout_s; True when all matched."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(pub.get_subscription_count() > 0 for pub in publishers.values()):
            time.sleep(0.2)  # matched on our side; give the other side's reader a moment too
            return True
        time.sleep(0.05)
    return False


def replay_live(bag: Path, speed: float, topic_map: dict[str, str], loop: bool = False,
                wait_s: float = 10.0) -> int:
    """Publish the bag's messages at the recorded rate x speed (deadline-paced)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from fault_monitor.bag.rosbag2 import replay_offer
    from fault_monitor.ros.msg_types import message_class

    rclpy.init()
    node = rclpy.create_node("replay")
    try:
        with BagReader(bag) as probe:
            channels = probe.topics()
        publishers = {}
        for source, info in channels.items():
            if info.decodable:
                topic = topic_map.get(source, source)
                publishers[source] = node.create_publisher(message_class(info.type_name), topic,
                                                           replay_offer(info.qos))
        node.get_logger().info(f"playing {bag} at x{speed:g}: {', '.join(topic_map.get(t, t) for t in publishers)}")
        if not wait_for_subscribers(node, publishers, wait_s):
            unmatched = [topic_map.get(t, t) for t, pub in publishers.items() if pub.get_subscription_count() == 0]
            node.get_logger().warning(f"no subscriber on {', '.join(unmatched)} after {wait_s:g} s; playing anyway")
        while True:
            start_wall, first_log = time.perf_counter(), None
            with BagReader(bag) as reader:
                for m in reader:
                    pub = publishers.get(m.topic)
                    if pub is None:
                        continue
                    if first_log is None:
                        first_log = m.log_time_ns
                    due = start_wall + (m.log_time_ns - first_log) / 1e9 / speed
                    delay = due - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    pub.publish(m.data)
                    if not rclpy.ok():
                        return 0
            if not loop:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="replay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="output MCAP (default: BAG with .replay.mcap)")
    parser.add_argument("--no-output", action="store_true", help="report only, no output bag")
    parser.add_argument("--live", action="store_true", help="publish on ROS topics instead of running offline")
    parser.add_argument("--speed", type=float, default=1.0, help="live: recorded rate x speed")
    parser.add_argument("--loop", action="store_true", help="live: play again and again")
    parser.add_argument("--wait-for-subscribers", type=float, default=10.0, metavar="SECONDS",
                        help="live: wait up to this long for a subscriber on every topic before playing (0: none)")
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped model)")
    parser.add_argument("--topic-map", action="append", default=[], metavar="FROM:=TO")
    parser.add_argument("--joint-map", action="append", default=[], metavar="FROM:=TO")
    parser.add_argument("--joints", default=None, help="comma-separated joints to monitor (default: the model's)")
    parser.add_argument("--hop", type=int, default=50, help="ms of sensor time between classifications")
    parser.add_argument("--debounce", type=int, default=3)
    parser.add_argument("--confidence-threshold", type=float, default=0.6)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for inference (offline)")
    args = parser.parse_args(argv)
    try:
        topic_map = parse_map(args.topic_map, "topic")
        joint_map = parse_map(args.joint_map, "joint")
        if not args.bag.is_file():
            raise UsageError(f"{args.bag}: no such file")
        if args.live:
            if args.speed <= 0:
                raise UsageError("--speed must be > 0")
            if args.wait_for_subscribers < 0:
                raise UsageError("--wait-for-subscribers must be >= 0")
            return replay_live(args.bag, args.speed, topic_map, args.loop, args.wait_for_subscribers)
        model = load_model(args.model)
        joints = tuple(args.joints.split(",")) if args.joints else tuple(model.meta.get("joint_names", []))
        config = PipelineConfig(joints=joints, hop=args.hop, debounce=args.debounce,
                                confidence_threshold=args.confidence_threshold, threads=args.threads)
        out = None if args.no_output else (args.out or args.bag.with_name(args.bag.stem + ".replay.mcap"))
        report, score = replay_offline(args.bag, out, model, config, topic_map, joint_map)
    except (UsageError, ModelLoadError, BagError, ValueError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 1
    print(report_text(report, score))
    if out is not None:
        base = out.with_suffix("")
        print(f"wrote {out}, {base}.report.json, {base}.report.md, {base}.timeline.png")
    states = report.input_counters["joint_states"]["samples"]
    if not states:
        print("replay: nothing usable was read (no joint samples)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
