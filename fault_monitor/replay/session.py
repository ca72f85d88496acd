"""Offline replay of one bag: every message through the monitor's own MonitorPipeline, in bag order.

The session hands each /joint_states and /joint_commands message's CDR bytes to
`MonitorPipeline.add` exactly as the node's raw subscriptions do (the pipeline queues,
decodes, validates and classifies; replay re-checks nothing), decodes /fault_truth with
`decode_message` (an undecodable one is counted), and collects what the pipeline says:
verdicts per hop (scored against the truth when there is one, kept as label changes,
written to the output bag) and time-base events. Each stream is also profiled (inputs.py)
so the report can say what the stream is. The output bag holds every input message (under
its monitor topic), /fault_label per hop and /diagnostics once per second of sensor time.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from fault_monitor.bag import BagMessage, BagWriter, decode_message, open_bag
from fault_monitor.labels import UnknownLabelError, get_label
from fault_monitor.model_io import LoadedModel
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig, PipelineOutput
from fault_monitor.pipeline.decode import peek_stamp_ns
from fault_monitor.replay.inputs import StreamProfile
from fault_monitor.replay.metadata import Payload, resolve_payload
from fault_monitor.replay.options import (COMMANDS, DIAGNOSTIC_ARRAY, DIAGNOSTICS_TOPIC, JOINT_STATE, LABEL_TOPIC,
                                          STATES, STREAM_OF_TOPIC, TRUTH, ReplayOptions, UsageError)
from fault_monitor.replay.outputs import prepare_directory
from fault_monitor.replay.timeline import CLASSIFYING, LabelChanges
from fault_monitor.identification import Calibration, calibrated, check_pairing
from fault_monitor.robot_model import RobotModel, RobotModelError, RobotParameters, build_robot_model
from fault_monitor.ros.fault_label import fault_label_message, status_values
from fault_monitor.ros.monitor_diagnostics import DiagnosticsTask
from fault_monitor.ros.stamps import parse_stamp, time_ns
from fault_monitor.scoring import Scorer
from fault_monitor.verdict import JointVerdict

MAX_EVENTS = 100
DIAGNOSTICS_PERIOD_NS = 1_000_000_000


class OfflineSession:
    """Feeds bag messages to a MonitorPipeline and collects everything it says."""

    def __init__(self, model: LoadedModel, options: ReplayOptions, robot: RobotModel | None = None,
                 writer: BagWriter | None = None, channel_qos: Callable[[str], list | None] = lambda topic: None
                 ) -> None:
        self.options = options
        self.monitored = options.monitored(model.joint_names)
        bag_names = options.bag_names(self.monitored)
        self.config = PipelineConfig(joints=bag_names, hop=options.hop, debounce=options.debounce,
                                     confidence_threshold=options.confidence_threshold, threads=options.threads)
        self.pipeline = MonitorPipeline(model, self.config, robot, clock_ns=time.perf_counter_ns)
        self.rename = {b: m for b, m in zip(bag_names, self.monitored) if b != m}
        self.writer = writer
        self.channel_qos = channel_qos
        self.diagnostics = None
        if writer is not None:
            self.diagnostics = DiagnosticsTask("replay", options.robot_name, self.pipeline, robot)
        self.scorer = Scorer()
        self.changes = LabelChanges()
        self.profiles = {STREAM_OF_TOPIC[t]: StreamProfile(t) for t in (STATES, COMMANDS)}
        self.routes: dict[str, tuple[str, str | None]] = {}      # bag topic -> (monitor topic, stream/TRUTH/None)
        self.types: dict[str, str] = {}                          # bag topic -> message type
        self.hops = self.classified_hops = 0
        self.events: list[dict] = []
        self.event_count = 0
        self.truth_messages = self.truth_undecodable = 0
        self._origin_set = False
        self._next_diagnostics_ns: int | None = None
        self._last_log_ns = 0

    # -- the way in ---------------------------------------------------------------------
    def feed(self, m: BagMessage) -> None:
        route = self.routes.get(m.topic)
        if route is None:
            route = self._route(m.topic, m.type_name)
        topic, stream = route
        self._last_log_ns = m.log_time_ns
        if self.writer is not None:
            self.writer.write_raw(topic, m.type_name, m.data, m.log_time_ns, m.publish_time_ns)
        if stream is None:
            return
        if stream == TRUTH:
            self._truth(m)
            return
        self.profiles[stream].add(m.data)
        if not self._origin_set and stream == "joint_states":
            stamp = peek_stamp_ns(m.data)
            if stamp:
                self.changes.origin_ns, self._origin_set = stamp, True
        out = self.pipeline.add(stream, m.data, time.perf_counter_ns())
        if out.hops or out.events:
            self._collect(out, m.log_time_ns)

    def finish(self) -> None:
        self._collect(self.pipeline.flush(), self._last_log_ns)
        for profile in self.profiles.values():
            profile.finish()

    def _route(self, bag_topic: str, type_name: str) -> tuple[str, str | None]:
        topic = self.options.monitor_topic(bag_topic)
        if topic in STREAM_OF_TOPIC and type_name != JOINT_STATE:
            raise UsageError(f"{bag_topic} is {type_name}, not {JOINT_STATE}: it cannot be {topic}")
        stream = STREAM_OF_TOPIC.get(topic) or (TRUTH if topic == TRUTH and type_name == DIAGNOSTIC_ARRAY else None)
        if self.writer is not None:
            self.writer.add_topic(topic, type_name, self.channel_qos(bag_topic) or None)
        self.routes[bag_topic] = (topic, stream)
        self.types[bag_topic] = type_name
        return topic, stream

    # -- what comes out ---------------------------------------------------------------------
    def _collect(self, out: PipelineOutput, log_time_ns: int) -> None:
        for event in out.events:
            self.event_count += 1
            if len(self.events) < MAX_EVENTS:
                self.events.append(dataclasses.asdict(event))
        for stamp, verdicts in out.hops:
            self._hop(stamp, verdicts, log_time_ns)

    def _hop(self, stamp: int, verdicts: list[JointVerdict], log_time_ns: int) -> None:
        named = [dataclasses.replace(v, joint=self.rename.get(v.joint, v.joint)) for v in verdicts] \
            if self.rename else verdicts
        self.hops += 1
        self.classified_hops += any(v.state in CLASSIFYING for v in named)
        for v in named:
            self.scorer.add_prediction(v.joint, stamp, v.label)
            self.changes.add(v, stamp)
        if self.writer is None:
            return
        self.diagnostics.record(verdicts)
        self.writer.write(LABEL_TOPIC, fault_label_message(named, self.options.robot_name, stamp), log_time_ns)
        if self._next_diagnostics_ns is None or stamp >= self._next_diagnostics_ns \
                or stamp < self._next_diagnostics_ns - 2 * DIAGNOSTICS_PERIOD_NS:   # also after a restart
            self.writer.write(DIAGNOSTICS_TOPIC, self.diagnostics.message(stamp, stamp), log_time_ns)
            self._next_diagnostics_ns = stamp + DIAGNOSTICS_PERIOD_NS

    def _truth(self, m: BagMessage) -> None:
        self.truth_messages += 1
        msg = decode_message(m.data, DIAGNOSTIC_ARRAY)
        if msg is None:
            self.truth_undecodable += 1
            return
        stamp = time_ns(msg.header.stamp)
        try:
            for status in msg.status:
                values = status_values(status)
                if values.get("label"):
                    joint = self.options.joint_map.get(status.name, status.name)
                    since = parse_stamp(values["since"]) if values.get("since") else stamp
                    self.scorer.add_truth(joint, since or stamp, get_label(values["label"]))
        except (UnknownLabelError, ValueError):
            self.truth_undecodable += 1


def robot_for(model: LoadedModel, monitored: tuple[str, ...], payload: Payload,
              calibration: Path | None = None) -> RobotModel | None:
    """Return the robot model the residual input needs, else None.

    The shipped URDF with the payload, and the arm's identified dynamics when given.
    """
    if model.spec.kind != "residual":
        return None
    try:
        robot = build_robot_model(None, monitored, RobotParameters(payload_kg=payload.kg))
        if calibration is None:
            return robot
        identified = Calibration.load(calibration)
        check_pairing(identified, model.spec.residual, f"--calibration {calibration}")
        return calibrated(robot, identified)
    except RobotModelError as exc:
        raise UsageError(f"robot model: {exc}") from None


def set_threads(threads: int) -> None:
    """Torch threads of this process: replay is a tool process, so it owns the setting."""
    import torch   # here, not at the top: `replay --help` and refused arguments never pay its import

    torch.set_num_threads(threads)


def open_writer(out: Path, bag: Path) -> BagWriter:
    prepare_directory(out.parent, "--out", out)
    writer = BagWriter(out, overwrite=True, custom_data={"generator": "fault_monitor replay", "source": str(bag)})
    writer.add_topic(LABEL_TOPIC, DIAGNOSTIC_ARRAY)
    writer.add_topic(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY)
    return writer


def run_session(bag: Path, model: LoadedModel, options: ReplayOptions, out: Path | None
                ) -> tuple[OfflineSession, object, Payload]:
    """Read `bag` through a session (writing `out` if given); returns (session, ReadReport, payload)."""
    monitored = options.monitored(model.joint_names)
    if len(monitored) != len(model.joint_names):
        raise UsageError(f"--joints: {len(monitored)} joints given; the model diagnoses {len(model.joint_names)} "
                         f"({', '.join(model.joint_names)}): name that many, in its order")
    payload = resolve_payload(options.payload_kg, bag, model.spec.kind == "residual")
    robot = robot_for(model, monitored, payload, options.calibration)
    set_threads(options.threads)
    reader = open_bag(bag)
    writer = None
    try:
        if out is not None:
            writer = open_writer(out, bag)
        session = OfflineSession(model, options, robot, writer,
                                 lambda topic: (info.qos if (info := reader.topics().get(topic)) else None))
        for m in reader:
            session.feed(m)
        session.finish()
    finally:
        reader.close()
        if writer is not None:
            writer.close()
    return session, reader.report, payload
