"""MonitorPipeline: serialized JointStates in, per-joint verdicts out, the same for node and replay.

The route of one sample, each step a stage of its own:

    add(stream, data, arrival)                     the node's raw callbacks, replay's bag messages
      -> queue the bytes until a hop may be due    (peek_stamp_ns: no decoding per message)
      -> decode.decode_joint_states                CDR -> rows, rejects counted
      -> streams.StreamBuffer.write                validation, ring buffers, time bases -> events
      -> features.FeatureStage.advance             residual front end over /joint_states
      -> classify.ClassifierStage.classify         every due window, one batched forward pass
      -> tracker.Tracker                           debounce, state, ambiguity, offset latch
      -> JointVerdict per joint                    latency computed here, once
    <- PipelineOutput(hops, events)                published by the node, written by replay

`tick(now)` (the node's timer) writes what is queued and reports STALE when /joint_states
stopped. Plain Python and numpy, no ROS.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fault_monitor.labels import LABELS
from fault_monitor.model_io import LoadedModel
from fault_monitor.pipeline.classify import ClassifierStage, HopWindows
from fault_monitor.pipeline.config import SAMPLE_PERIOD_NS, STREAMS, PipelineConfig
from fault_monitor.pipeline.decode import decode_joint_states, peek_stamp_ns
from fault_monitor.pipeline.features import FeatureStage
from fault_monitor.pipeline.streams import StreamBuffer, StreamEvent
from fault_monitor.pipeline.tracker import Decision, Tracker
from fault_monitor.robot_model import RobotModel
from fault_monitor.verdict import JointVerdict, State


@dataclass
class PipelineOutput:
    hops: list[tuple[int, list[JointVerdict]]] = field(default_factory=list)   # (stamp_ns, verdicts) in order
    events: list[StreamEvent] = field(default_factory=list)

    def extend(self, other: "PipelineOutput") -> None:
        self.hops.extend(other.hops)
        self.events.extend(other.events)


class MonitorPipeline:
    def __init__(self, model: LoadedModel, config: PipelineConfig, robot: RobotModel | None = None,
                 clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self.model = model
        self.config = config
        self.joints = config.joints
        self.window = model.window
        model_joints = model.joint_names
        # A foreign robot's joints map onto the training arm's by position when the names differ.
        order = [model_joints.index(n) if n in model_joints else i for i, n in enumerate(self.joints)]
        if max(order) >= model.spec.joints or len(self.joints) != model.spec.joints:
            raise ValueError(f"{len(self.joints)} joints monitored but the model was trained on {model.spec.joints}")
        self.spec = model.spec.select_fusion(order)
        self.clock_ns = clock_ns
        self.capacity = self.window + config.slack
        tolerance = config.jump_tolerance
        self.streams = {s: StreamBuffer(s, self.joints, self.capacity, tolerance) for s in STREAMS}
        self.features = FeatureStage(self.spec, robot, len(self.joints), self.capacity)
        if model.backend is None:
            model.use_backend(threads=config.threads)
        self.classifier = ClassifierStage(model, self.spec)
        self.tracker = Tracker(len(self.joints), config.debounce, config.confidence_threshold)
        self._queued: dict[str, tuple[list[bytes], list[int]]] = {s: ([], []) for s in STREAMS}
        self.next_boundary = -1
        self._last_stale_ns = -1          # wall clock of the last STALE verdicts of the current silence
        self.events_seen: Counter = Counter()
        self.hops_published = 0

    @property
    def counters(self):
        return {s: b.counters for s, b in self.streams.items()}

    # -- the way in -----------------------------------------------------------------
    def add(self, stream: str, data: bytes, arrival_ns: int) -> PipelineOutput:
        """One serialized JointState of `stream`; returns every hop it completed (often none)."""
        if stream not in self._queued:
            raise ValueError(f"unknown stream {stream!r}; expected one of {STREAMS}")
        datas, arrivals = self._queued[stream]
        datas.append(data)
        arrivals.append(arrival_ns)
        stamp = peek_stamp_ns(data)
        due = stamp is not None and self.next_boundary >= 0 and \
            (stamp + SAMPLE_PERIOD_NS // 2) // SAMPLE_PERIOD_NS >= self.next_boundary
        if due or len(datas) >= self.config.queue_limit:
            return self.flush()
        return PipelineOutput()

    def tick(self, now_ns: int) -> PipelineOutput:
        """Timer (any period): STALE verdicts, one per hop, once /joint_states has been silent for stale_timeout.

        It writes the queue only when a stream left it waiting for a hop or more, or before saying STALE:
        while messages flow, the hop boundaries write them, and a write costs the same for one message as
        for fifty.
        """
        hop_ns = self.config.hop * SAMPLE_PERIOD_NS
        waiting = any(arrivals and now_ns - arrivals[0] >= hop_ns for _, arrivals in self._queued.values())
        out = self.flush() if waiting or self._silent(now_ns) else PipelineOutput()
        if not self._silent(now_ns):
            self._last_stale_ns = -1
        elif self._last_stale_ns < 0 or now_ns - self._last_stale_ns >= hop_ns:
            self._last_stale_ns = now_ns
            stamp = max(self.streams["joint_states"].newest, 0) * SAMPLE_PERIOD_NS
            decisions = [self.tracker.not_classified(j, State.STALE) for j in range(len(self.joints))]
            out.hops.append((stamp, self._verdicts(decisions, stamp, None)))
        return out

    def _silent(self, now_ns: int) -> bool:
        last = self.streams["joint_states"].counters.last_arrival_ns
        return not last or now_ns - last >= self.config.stale_timeout_s * 1e9

    def flush(self) -> PipelineOutput:
        """Write every queued message, then classify every hop both streams have passed."""
        out = PipelineOutput()
        for stream, (datas, arrivals) in self._queued.items():
            if datas:
                self._queued[stream] = ([], [])
                out.events += self._write(stream, datas, arrivals)
        out.extend(self._classify_due())
        return out

    def clear_latches(self) -> int:
        return self.tracker.clear_latches()

    def set_robot(self, robot: RobotModel) -> None:
        self.features.set_robot(robot)

    # -- stages -----------------------------------------------------------------------
    def _write(self, stream: str, datas: list[bytes], arrivals: list[int]) -> list[StreamEvent]:
        buffer = self.streams[stream]
        arrival = np.asarray(arrivals, dtype=np.int64)
        self._count_stalls(buffer.counters, arrival)
        rejected: Counter = Counter()
        rows = decode_joint_states(stream, datas, rejected)
        buffer.counters.messages += sum(rejected.values())
        buffer.counters.rejected.update(rejected)
        events = []
        for run in rows:
            events += buffer.write(run, arrival[run.order])
        for event in events:
            self.events_seen[(event.stream, event.kind)] += 1
            if event.stream == "joint_states":  # a new time base: residuals, boundaries and labels start over
                self.features.reset()
                self.tracker.reset()
                self.next_boundary = -1
        if self.next_boundary < 0 and self.streams["joint_states"].newest >= 0:
            first = self.streams["joint_states"].oldest()
            self.next_boundary = (first // self.config.hop + 1) * self.config.hop
        return events

    def _count_stalls(self, counters, arrival: np.ndarray) -> None:
        """Count silences of stale_timeout or longer before or between these messages (the stream came back).

        A paused source whose stamps go on where they stopped leaves no other trace.
        """
        times = np.concatenate(([counters.last_arrival_ns], arrival)) if counters.last_arrival_ns else arrival
        silences = np.diff(times) / 1e9
        away = silences[silences >= self.config.stale_timeout_s]
        if away.size:
            counters.stalls += int(away.size)
            counters.longest_stall_s = max(counters.longest_stall_s, round(float(away.max()), 3))

    def _commands_follow(self) -> bool:
        """Tell whether the command stream is alive and close enough behind the states to wait for it."""
        states, commands = self.streams["joint_states"].newest, self.streams["joint_commands"].newest
        return commands >= 0 and states - commands <= self.config.reference_timeout_s * 1000

    def _classify_due(self) -> PipelineOutput:
        out = PipelineOutput()
        states = self.streams["joint_states"]
        if states.newest < 0 or self.next_boundary < 0:
            return out
        frontier = states.newest
        if self._commands_follow():
            frontier = min(frontier, self.streams["joint_commands"].newest)
        hop = self.config.hop
        if frontier < self.next_boundary:
            # The boundary's states are complete, its commands still on their way: run the residual front
            # end now, outside the label's latency.
            if states.newest >= self.next_boundary and states.present(np.array([self.next_boundary])).all():
                self.features.advance(states, self.next_boundary)
            return out
        # Never more hops than the buffers hold: a long silence or a jump is not walked hop by hop.
        first = max(self.next_boundary, frontier - self.capacity + 1)
        boundaries = list(range(-(-first // hop) * hop, frontier + 1, hop))
        self.next_boundary = (frontier // hop + 1) * hop
        if not boundaries:
            return out
        self.features.advance(states, boundaries[-1])
        for hop_windows in self.classifier.classify(boundaries, states, self.streams["joint_commands"],
                                                    self.features, self.clock_ns):
            stamp = hop_windows.boundary * SAMPLE_PERIOD_NS
            out.hops.append((stamp, self._verdicts(self._decide(hop_windows), stamp, hop_windows.boundary)))
        return out

    def _decide(self, hop: HopWindows) -> list[Decision]:
        no_reference = self.spec.kind != "residual" and not self._commands_follow()
        stamp = hop.boundary * SAMPLE_PERIOD_NS
        self.tracker.note_jumps(self._newest_jumps(hop.boundary), stamp)
        decided = self.tracker.classify_hop([(j, p, hop.hidden[j]) for j, p in enumerate(hop.probabilities)
                                             if p is not None], hop.commands, stamp)
        state = State.NO_REFERENCE if no_reference else State.INSUFFICIENT_DATA
        return [decided[j] if j in decided else self.tracker.not_classified(j, state)
                for j in range(len(hop.probabilities))]

    def _newest_jumps(self, boundary: int) -> np.ndarray:
        """Return every joint's largest position jump in the newest hop, (J,) rad (0 below the threshold)."""
        if not self.features.active:
            return np.zeros(len(self.joints))
        index = np.arange(boundary - self.config.hop + 1, boundary + 1)
        jumps = np.where(self.features.valid(index)[:, None], self.features.gather("jump", index), 0.0)   # (hop, J)
        largest = jumps[np.argmax(np.abs(jumps), axis=0), np.arange(jumps.shape[1])]
        return np.where(np.abs(largest) > self.model.observability.jump_threshold, largest, 0.0)

    def _verdicts(self, decisions: list[Decision], stamp_ns: int, boundary: int | None) -> list[JointVerdict]:
        """Verdicts of one hop; latency = now - arrival of the later message of the window's last sample."""
        arrival = 0
        if boundary is not None:
            arrival = max(self.streams[s].arrival_of(boundary) for s in STREAMS)
        latency = (self.clock_ns() - arrival) / 1e6 if arrival else float("nan")
        start = stamp_ns - (self.window - 1) * SAMPLE_PERIOD_NS
        self.hops_published += 1
        return [JointVerdict(joint=self.joints[j], state=d.state, label=d.label, raw_label=d.raw,
                             confidence=d.confidence, probabilities=d.probabilities, since_ns=d.since_ns,
                             window_start_ns=start, window_end_ns=stamp_ns, latency_ms=latency,
                             ambiguous_with=d.ambiguous_with, latched=d.latched,
                             held_by="" if d.held_by is None else self.joints[d.held_by],
                             held_because=d.held_because)
                for j, d in enumerate(decisions)]

    # -- statistics -------------------------------------------------------------------
    def buffer_fill(self) -> list[float]:
        """Fraction of each joint's latest window present in /joint_states (0..1)."""
        states = self.streams["joint_states"]
        if states.newest < 0:
            return [0.0] * len(self.joints)
        index = np.arange(states.newest - self.window + 1, states.newest + 1)
        return states.present(index).mean(axis=0).tolist()


__all__ = ["LABELS", "MonitorPipeline", "PipelineOutput"]
