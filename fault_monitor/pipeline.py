"""The monitor's pipeline: ring buffers -> Eq. 12 fusion -> DCNN -> debounced labels.

Plain Python and numpy, no ROS: the `monitor` node feeds it one message at a time,
`replay` feeds it blocks read from a bag; both call the same methods on the same object.

Samples are indexed by their header stamp (index = round(stamp / 1 ms)), never by arrival
time, so /joint_states and /joint_commands align exactly. Per monitored joint the ring
buffers hold the sensor position, the measured torque and the reference position, and
for every slot the sample index written there: a window is complete for a joint only if
all N1 of its samples are present in both streams. Every `hop` samples of sensor time
(at stamps that are multiples of the hop) the windows of all complete joints are fused
with `fusion.fuse` (the function training used), normalised by the model and classified
in one batched forward pass. A joint whose window has a gap is reported as
insufficient data until the buffer has refilled: a label is never computed across a gap.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from fault_monitor.fusion import fuse
from fault_monitor.labels import LABELS, FaultLabel
from fault_monitor.model_input import classifier_input
from fault_monitor.model_io import LoadedModel
from fault_monitor.verdict import JointVerdict, State

SAMPLE_PERIOD_NS = 1_000_000
STREAMS = ("joint_states", "joint_commands")
RESTART_GRACE_NS = 2_000_000_000   # arrival time after a restart during which old-base samples are dropped
REJECT_REASONS = ("zero_stamp", "length_mismatch", "non_finite", "missing_effort", "missing_position",
                  "duplicate_stamp", "too_old", "before_restart")


@dataclass(frozen=True)
class PipelineConfig:
    joints: tuple[str, ...]
    hop: int = 50                        # samples (ms of sensor time) between classifications
    debounce: int = 3                    # consecutive agreeing confident windows to change the label
    confidence_threshold: float = 0.6    # below: WARN, and the window does not count for debounce
    stale_timeout_s: float = 0.5         # no /joint_states for this long (wall clock): STALE
    reference_timeout_s: float = 0.5     # commands this far behind the states (sensor time): no reference
    reset_after_s: float = 1.0           # stamps jumping back further than this: a restart, reset
    slack: int = 4096                    # samples kept beyond N1 (late, out-of-order samples; blocks)
    threads: int = 1                     # torch threads: 1 online (beside the robot), more for replay

    def __post_init__(self) -> None:
        if not self.joints:
            raise ValueError("joints: at least one joint to monitor")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"joints: duplicate names in {list(self.joints)}")
        if self.hop < 1 or self.debounce < 1:
            raise ValueError("hop and debounce must be >= 1")
        if not 0.0 <= self.confidence_threshold <= 1.0:
            raise ValueError("confidence_threshold must lie in [0, 1]")
        if self.stale_timeout_s <= 0 or self.reference_timeout_s <= 0 or self.reset_after_s <= 0:
            raise ValueError("timeouts must be > 0")


@dataclass
class StreamCounters:
    messages: int = 0
    samples: int = 0                     # (message, joint) samples written
    out_of_order: int = 0
    gaps: int = 0
    dropped_samples: int = 0             # samples skipped over by gaps
    unknown_joint_messages: int = 0      # messages naming joints the monitor does not watch
    missing_joint_messages: int = 0      # messages lacking a monitored joint
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    last_arrival_ns: int = 0
    first_arrival_ns: int = 0


@dataclass
class JointTrack:
    """Debounce state of one joint."""

    current: FaultLabel | None = None
    since_ns: int = 0
    candidate: FaultLabel | None = None
    run: int = 0


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


class MonitorPipeline:
    def __init__(self, model: LoadedModel, config: PipelineConfig,
                 clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self.model = model
        self.config = config
        self.window = model.window
        self.joints = config.joints
        model_joints = list(model.meta.get("joint_names", []))
        # Coefficients of Eq. 12 per monitored joint: by name when the model knows the
        # joint, else by position (a foreign robot's joints map onto the training arm's).
        order = [model_joints.index(n) if n in model_joints else i for i, n in enumerate(self.joints)]
        if max(order) >= len(model.fusion.a):
            raise ValueError(f"{len(self.joints)} joints monitored but the model's fusion has coefficients for "
                             f"{len(model.fusion.a)}")
        self.fusion = model.fusion.select(order)
        self.clock_ns = clock_ns
        torch_threads(config.threads)  # online: 1, the monitor runs beside the robot's own software
        self.capacity = self.window + config.slack
        self.max_block = config.slack // 2
        self.counters = {s: StreamCounters() for s in STREAMS}
        self.time_resets = 0
        self.windows_classified = 0
        self.windows_incomplete = 0
        self.inference_ms: list[float] = []
        self.latency_ms: list[float] = []
        self._column_cache: dict[tuple[str, ...], np.ndarray] = {}
        self._pending: list[tuple[int, list[JointVerdict]]] = []  # classified inside a long push_block
        self._queued: dict[str, tuple[list, list]] = {s: ([], []) for s in STREAMS}
        self.queue_limit = 25
        self.reset()

    # -- state -----------------------------------------------------------------------
    def reset(self) -> None:
        """Empty every buffer and forget every label (a restart of the data source)."""
        j, c = len(self.joints), self.capacity
        self.position = np.full((c, j), np.nan)
        self.torque = np.full((c, j), np.nan)
        self.reference = np.full((c, j), np.nan)
        self.state_index = np.full((c, j), -1, dtype=np.int64)
        self.command_index = np.full((c, j), -1, dtype=np.int64)
        self.state_arrival = np.zeros(c, dtype=np.int64)
        self.command_arrival = np.zeros(c, dtype=np.int64)
        self.last_state = -1          # highest sample index seen per stream
        self.last_command = -1
        self.next_boundary = -1       # next hop boundary (sample index) to classify
        # After a restart, samples of the old time base may still be queued on the other
        # stream's subscription: for a short while they are dropped (and counted), else
        # they would look like a second restart once the new time base arrives.
        self.old_base_floor = -1
        self.old_base_until_ns = 0
        self.tracks = [JointTrack() for _ in self.joints]

    # -- ingestion -------------------------------------------------------------------
    def _columns(self, names: tuple[str, ...], counters: StreamCounters) -> np.ndarray:
        """Message column of each monitored joint (-1: absent); counts unknown/missing names."""
        cols = self._column_cache.get(names)
        if cols is None:
            cols = np.array([names.index(n) if n in names else -1 for n in self.joints], dtype=np.int64)
            self._column_cache[names] = cols
        if (cols < 0).any():
            counters.missing_joint_messages += 1
        if len(names) > int((cols >= 0).sum()):
            counters.unknown_joint_messages += 1
        return cols

    def enqueue(self, stream: str, stamp_ns: int, names: Sequence[str], values: Sequence[Sequence[float]],
                arrival_ns: int) -> bool:
        """Queue one message (the node's 1 kHz callbacks stay cheap); True when `flush` is due:
        the message may complete a window, or the queue holds `queue_limit` messages."""
        queue = self._queued[stream]
        queue[0].append((stamp_ns, names, values))
        queue[1].append(arrival_ns)
        index = (stamp_ns + SAMPLE_PERIOD_NS // 2) // SAMPLE_PERIOD_NS
        return index >= self.next_boundary or len(queue[0]) >= self.queue_limit

    def flush(self) -> list[tuple[int, list[JointVerdict]]]:
        """Write every queued message, then classify what became due (see `process`)."""
        for stream, (messages, arrivals) in self._queued.items():
            if messages:
                self.push_messages(stream, messages, arrivals)
                self._queued[stream] = ([], [])
        return self.process()

    def push_message(self, stream: str, stamp_ns: int, names: Sequence[str], values: Sequence[Sequence[float]],
                     arrival_ns: int) -> int:
        """One JointState: `values` = (position, effort) for states, (position,) for commands."""
        return self.push_messages(stream, [(stamp_ns, names, values)], [arrival_ns])

    def push_messages(self, stream: str, messages: list[tuple[int, Sequence[str], Sequence[Sequence[float]]]],
                      arrivals: list[int]) -> int:
        """Messages (stamp_ns, names, values) as they arrived; validates and counts every problem.

        Consecutive messages with the same joint names are written as one block.
        Returns the number of (sample, joint) values written."""
        counters = self.counters[stream]
        written = 0
        run: list[int] = []
        run_names: tuple[str, ...] | None = None

        def flush() -> int:
            if not run:
                return 0
            stamps = np.fromiter((messages[i][0] for i in run), dtype=np.int64, count=len(run))
            columns = [np.array([messages[i][2][f] for i in run], dtype=np.float64)
                       for f in range(len(messages[run[0]][2]))]
            return self.push_block(stream, stamps, run_names, columns, np.asarray([arrivals[i] for i in run]))

        for i, (stamp, names, values) in enumerate(messages):
            n = len(names)
            problem = None
            for field_name, column in zip(("position", "effort"), values):
                if len(column) == 0:
                    problem = f"missing_{field_name}"
                    break
                if len(column) != n:
                    problem = "length_mismatch"
                    break
            if problem:
                counters.messages += 1
                counters.rejected[problem] += 1
                continue
            key = tuple(names)
            if key != run_names:
                written += flush()
                run, run_names = [], key
            run.append(i)
        return written + flush()

    def push_block(self, stream: str, stamps_ns: np.ndarray, names: tuple[str, ...], arrays: list[np.ndarray],
                   arrival_ns: int | np.ndarray) -> int:
        """Rows of messages that share one joint-name list (replay's bulk path; also what
        push_messages ends in). arrays: [(N, M) position, (N, M) effort] for states,
        [(N, M) position] for commands. Returns the (sample, joint) values written."""
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r}")
        n_rows = int(stamps_ns.shape[0])
        arrival = np.broadcast_to(np.asarray(arrival_ns, dtype=np.int64), (n_rows,))
        if n_rows > self.max_block:  # keep every due window inside the ring buffer
            written = 0
            for s in range(0, n_rows, self.max_block):
                part = slice(s, s + self.max_block)
                written += self.push_block(stream, stamps_ns[part], names, [a[part] for a in arrays], arrival[part])
                self._pending.extend(self._classify_due())
            return written
        counters = self.counters[stream]
        counters.messages += n_rows
        if not n_rows:
            return 0
        if counters.first_arrival_ns == 0:
            counters.first_arrival_ns = int(arrival[0])
        counters.last_arrival_ns = int(arrival[-1])
        cols = self._columns(names, counters)
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        valid = stamps > 0
        counters.rejected["zero_stamp"] += int((~valid).sum())
        index = (stamps[valid] + SAMPLE_PERIOD_NS // 2) // SAMPLE_PERIOD_NS
        return self._write_rows(stream, index, cols, [a[valid] for a in arrays], arrival[valid], counters)

    def _write_rows(self, stream: str, index: np.ndarray, cols: np.ndarray, rows: list[np.ndarray],
                    arrival: np.ndarray, counters: StreamCounters) -> int:
        if not index.size:
            return 0
        # A source restart: a sample far behind the newest one seen. Write what came before
        # it, reset, and go on with the new time base.
        newest = max(self.last_state, self.last_command)
        tolerance = int(self.config.reset_after_s * 1000)
        if self.old_base_floor >= 0 and arrival[0] > self.old_base_until_ns:
            self.old_base_floor = -1  # the grace period is over
        if self.old_base_floor >= 0:
            old_base = (index >= self.old_base_floor) & (index > newest + tolerance) & (arrival <= self.old_base_until_ns)
            if old_base.any():
                counters.rejected["before_restart"] += int(old_base.sum())
                keep = ~old_base
                index, rows, arrival = index[keep], [a[keep] for a in rows], arrival[keep]
                if not index.size:
                    return 0
        before = np.maximum.accumulate(np.concatenate(([newest], index)))[:-1]
        restart = (before >= 0) & (index < before - tolerance)
        if restart.any():
            r = int(np.argmax(restart))
            written = self._write_rows(stream, index[:r], cols, [a[:r] for a in rows], arrival[:r], counters)
            self.time_resets += 1
            self.reset()
            self.old_base_floor = int(before[r]) - tolerance
            self.old_base_until_ns = int(arrival[r]) + RESTART_GRACE_NS
            return written + self._write_rows(stream, index[r:], cols, [a[r:] for a in rows], arrival[r:], counters)
        is_state = stream == "joint_states"
        last = self.last_state if is_state else self.last_command
        store = self.state_index if is_state else self.command_index
        previous = np.maximum.accumulate(np.concatenate(([last], index)))[:-1]  # highest index before each row
        seen = previous >= 0
        too_old = seen & (index <= previous - (self.capacity - self.window))
        present = np.flatnonzero(cols >= 0)
        slots = index % self.capacity
        _, first = np.unique(index, return_index=True)
        repeated = np.ones(index.size, dtype=bool)
        repeated[first] = False
        already = (store[slots][:, present] == index[:, None]).all(axis=1) if present.size else np.zeros_like(repeated)
        duplicate = (repeated | already) & ~too_old
        keep = ~too_old & ~duplicate
        counters.rejected["too_old"] += int(too_old.sum())
        counters.rejected["duplicate_stamp"] += int(duplicate.sum())
        if not keep.any():
            return 0
        index, slots, arrival, previous, seen = index[keep], slots[keep], arrival[keep], previous[keep], seen[keep]
        values = [a[keep][:, cols[present]] for a in rows]                      # (K, P) per field
        finite = np.logical_and.reduce([np.isfinite(v) for v in values])        # (K, P)
        counters.rejected["non_finite"] += int((~finite.all(axis=1)).sum())
        counters.out_of_order += int((seen & (index < previous)).sum())
        jump = seen & (index > previous + 1)
        counters.gaps += int(jump.sum())
        counters.dropped_samples += int((index - previous - 1)[jump].sum())
        if self.next_boundary < 0:  # the first hop boundary after the first sample ever seen
            self.next_boundary = (int(index[0]) // self.config.hop + 1) * self.config.hop
        # Only this message's joints are touched: another message may carry the others.
        store[slots[:, None], present[None, :]] = np.where(finite, index[:, None], -1)
        if is_state:
            self.position[slots[:, None], present[None, :]] = values[0]
            self.torque[slots[:, None], present[None, :]] = values[1]
            self.state_arrival[slots] = arrival
            self.last_state = max(self.last_state, int(index.max()))
        else:
            self.reference[slots[:, None], present[None, :]] = values[0]
            self.command_arrival[slots] = arrival
            self.last_command = max(self.last_command, int(index.max()))
        written = int(finite.sum())
        counters.samples += written
        return written

    # -- classification --------------------------------------------------------------
    def process(self) -> list[tuple[int, list[JointVerdict]]]:
        """Classify every hop boundary that both streams have passed.

        Returns (stamp_ns of the window's last sample, one verdict per joint) per boundary,
        in order, including those classified while a long block was being pushed."""
        results = self._pending + self._classify_due()
        self._pending = []
        return results

    def _has_reference(self) -> bool:
        lag = self.last_state - self.last_command
        return self.last_command >= 0 and lag <= self.config.reference_timeout_s * 1000

    def _classify_due(self) -> list[tuple[int, list[JointVerdict]]]:
        hop, n1 = self.config.hop, self.window
        if self.last_state < 0 or self.next_boundary < 0:
            return []
        results: list[tuple[int, list[JointVerdict]]] = []
        if not self._has_reference():
            # No reference: report at the states' pace, claim nothing.
            while self.next_boundary <= self.last_state:
                stamp = self.next_boundary * SAMPLE_PERIOD_NS
                results.append((stamp, [self._verdict(j, State.NO_REFERENCE, None, None, stamp)
                                        for j in range(len(self.joints))]))
                self.next_boundary += hop
            return results
        frontier = min(self.last_state, self.last_command)
        boundaries = list(range(self.next_boundary, frontier + 1, hop))
        if not boundaries:
            return results
        self.next_boundary = boundaries[-1] + hop
        # Gather every complete window of every due boundary: one batched forward pass.
        offsets = np.arange(-n1 + 1, 1)
        complete = np.zeros((len(boundaries), len(self.joints)), dtype=bool)
        for i, b in enumerate(boundaries):
            expected = (b + offsets)[:, None]
            slots = (b + offsets) % self.capacity
            complete[i] = ((self.state_index[slots] == expected) & (self.command_index[slots] == expected)).all(0)
        if self.model.context:  # the classifier reads every joint: all must be complete
            complete &= complete.all(axis=1, keepdims=True)
        picks = np.argwhere(complete)
        probabilities = np.empty((len(picks), len(LABELS)), dtype=np.float32)
        if len(picks):
            due = np.unique(picks[:, 0])
            slots = (np.asarray(boundaries)[due, None] + offsets[None, :]) % self.capacity  # (B, N1)
            # (B, J, N1) per stream -> fuse, the function training used -> (B, J, C, N1)
            fused = fuse(self.position[slots].transpose(0, 2, 1), self.reference[slots].transpose(0, 2, 1),
                         self.torque[slots].transpose(0, 2, 1), self.fusion)
            x = classifier_input(fused[np.searchsorted(due, picks[:, 0])], picks[:, 1], self.model.context)
            start = self.clock_ns()
            for s in range(0, len(x), 512):
                probabilities[s: s + 512] = self.model.predict_proba(x[s: s + 512])
            self.inference_ms.append((self.clock_ns() - start) / 1e6)
        self.windows_classified += len(picks)
        self.windows_incomplete += int((~complete).sum())
        row = {tuple(p): k for k, p in enumerate(picks.tolist())}
        for i, b in enumerate(boundaries):
            stamp = b * SAMPLE_PERIOD_NS
            verdicts = []
            for j in range(len(self.joints)):
                k = row.get((i, j))
                if k is None:
                    self.tracks[j].run = 0
                    verdicts.append(self._verdict(j, State.INSUFFICIENT_DATA, None, None, stamp))
                else:
                    verdicts.append(self._classified(j, probabilities[k], stamp))
            results.append((stamp, verdicts))
        return results

    def _classified(self, j: int, probabilities: np.ndarray, stamp: int) -> JointVerdict:
        k = int(np.argmax(probabilities))
        raw, confidence = LABELS[k], float(probabilities[k])
        track = self.tracks[j]
        confident = confidence >= self.config.confidence_threshold
        if confident and raw is track.candidate:
            track.run += 1
        elif confident:
            track.candidate, track.run = raw, 1
        else:
            track.run = 0
        if track.run >= self.config.debounce and raw is not track.current:
            track.current, track.since_ns = raw, stamp
        state = State.CLASSIFIED if confident else State.LOW_CONFIDENCE
        return self._verdict(j, state, raw, probabilities, stamp, confidence)

    def _verdict(self, j: int, state: State, raw: FaultLabel | None, probabilities: np.ndarray | None,
                 stamp: int, confidence: float = 0.0) -> JointVerdict:
        track = self.tracks[j]
        arrival = self.arrival_ns(stamp)
        latency = (self.clock_ns() - arrival) / 1e6 if arrival else float("nan")
        return JointVerdict(
            joint=self.joints[j], state=state, label=track.current, raw_label=raw, confidence=confidence,
            probabilities=tuple(float(p) for p in probabilities) if probabilities is not None else (),
            since_ns=track.since_ns, window_start_ns=stamp - (self.window - 1) * SAMPLE_PERIOD_NS,
            window_end_ns=stamp, latency_ms=latency)

    def arrival_ns(self, stamp_ns: int) -> int:
        """Arrival time (clock_ns) of the later of the two messages of sample `stamp_ns` (0: unknown)."""
        slot = (stamp_ns // SAMPLE_PERIOD_NS) % self.capacity
        return int(max(self.state_arrival[slot], self.command_arrival[slot]))

    def stale_verdicts(self, now_ns: int) -> list[JointVerdict] | None:
        """STALE verdicts for every joint if no /joint_states arrived within the timeout."""
        last = self.counters["joint_states"].last_arrival_ns
        if last and now_ns - last < self.config.stale_timeout_s * 1e9:
            return None
        stamp = max(self.last_state, 0) * SAMPLE_PERIOD_NS
        return [self._verdict(j, State.STALE, None, None, stamp) for j in range(len(self.joints))]

    # -- statistics --------------------------------------------------------------------
    def buffer_fill(self) -> list[float]:
        """Fraction of each joint's latest window present in both streams (0..1)."""
        if self.last_state < 0:
            return [0.0] * len(self.joints)
        end = min(self.last_state, max(self.last_command, 0))
        idx = np.arange(end - self.window + 1, end + 1)
        slots = idx % self.capacity
        ok = (self.state_index[slots] == idx[:, None]) & (self.command_index[slots] == idx[:, None])
        return ok.mean(axis=0).tolist()

    def inference_percentiles(self) -> tuple[float, float]:
        recent = self.inference_ms[-1000:]
        return _percentile(recent, 50), _percentile(recent, 99)


def feed_streams(pipeline: MonitorPipeline, stamps_ns: np.ndarray, names: Sequence[str], q_sensor: np.ndarray,
                 tau_meas: np.ndarray, q_ref: np.ndarray, block: int = 1000,
                 arrival_ns: Callable[[], int] = lambda: 0) -> list[tuple[int, list[JointVerdict]]]:
    """Offline: (T, J) sample arrays through the pipeline as /joint_states and /joint_commands
    blocks of `block` samples; every classified hop, in order."""
    results = []
    for s in range(0, len(stamps_ns), block):
        part = slice(s, s + block)
        now = arrival_ns()
        pipeline.push_block("joint_states", stamps_ns[part], names, [q_sensor[part], tau_meas[part]], now)
        pipeline.push_block("joint_commands", stamps_ns[part], names, [q_ref[part]], now)
        results.extend(pipeline.process())
    return results


def torch_threads(n: int = 1) -> None:
    """Inference on one thread: the monitor must not steal the robot's cores."""
    torch.set_num_threads(n)
