"""What the status page shows, as plain data: per-joint tiles, label changes, the fused signal.

`LiveStatus` is fed by the dashboard node's ROS callbacks (any thread) and read by the page
server, which sends a client `hello()` when it connects and then whatever `updates()`
returns, a few times a second:
  {"type": "status", "joints": [...]}      the latest /fault_label, one entry per joint
  {"type": "change", "change": {...}}      a joint's label changed (sequence-numbered, so a
                                           client that got it in hello skips the repeat)
  {"type": "fused", ...}                   Eq. 12 (fault_monitor.fusion.fuse) of the newest
                                           samples, thinned to `fused_rate_hz`
The fused signal pairs /joint_states with the /joint_commands message of the SAME header
stamp (reference - sensor must compare one instant), exactly as the classifier sees it,
with the shipped model's coefficients.
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict, deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from fault_monitor.dashboards.streams import Decimator, header_stamp_ns
from fault_monitor.ros.fault_label import status_values
from fault_monitor.ros.stamps import level_int, parse_stamp, time_ns
from fault_monitor.fusion import Fusion, fuse
from fault_monitor.labels import LABELS
from fault_monitor.resources import share_path
from fault_monitor.verdict import Level, State

MODEL_INFO = "models/dcnn.json"
LEVEL_NAMES = {int(level): level.name for level in Level}
CLASSIFIED_STATES = (State.CLASSIFIED.value, State.LOW_CONFIDENCE.value)
PENDING_LIMIT = 256            # samples (ms at 1 kHz) a stream may run ahead of the other
CONFIDENCE_HISTORY_S = 60.0    # what a page opened now shows at once (the charts' spans)
FUSED_HISTORY_S = 10.0


@dataclass(frozen=True)
class JointStatus:
    """One joint's entry of a /fault_label message, decoded for display."""

    joint: str
    level: int
    label: str                   # "F6", or "" (no label yet)
    message: str                 # "F6 actuator_offset", "insufficient data: ...", ...
    confidence: float | None
    since_ns: int | None
    state: str
    window_end_ns: int | None
    latency_ms: float | None

    @classmethod
    def from_status(cls, status) -> "JointStatus":
        """From a diagnostic_msgs/DiagnosticStatus (fault_monitor.ros.fault_label contract).

        Confidence only where a window was classified: a not-yet-full or stale buffer
        reports 0, which is no probability of anything.
        """
        values = status_values(status)
        state = values.get("state", "")
        confidence = _number(values.get("confidence")) if state in CLASSIFIED_STATES else None
        return cls(joint=status.name, level=level_int(status.level), label=values.get("label", ""),
                   message=status.message, confidence=confidence,
                   since_ns=_stamp(values.get("since")), state=state,
                   window_end_ns=_stamp(values.get("window_end")), latency_ms=_number(values.get("latency_ms")))

    def to_json(self) -> dict:
        d = asdict(self)
        d["level_name"] = LEVEL_NAMES.get(self.level, str(self.level))
        return d


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text not in (None, "") else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def _stamp(text: str | None) -> int | None:
    try:
        return parse_stamp(text) if text else None
    except ValueError:
        return None


@dataclass(frozen=True)
class LabelChange:
    seq: int
    joint: str
    stamp_ns: int                # sensor time of the window that brought the new label
    previous: str                # "" at a joint's first appearance
    label: str
    level: int
    message: str
    confidence: float | None

    def to_json(self) -> dict:
        return asdict(self) | {"level_name": LEVEL_NAMES.get(self.level, str(self.level))}


class StatusBoard:
    """The current status of every joint, and the log of label changes."""

    def __init__(self, history: int = 200) -> None:
        self.current: dict[str, JointStatus] = {}
        self.changes: deque[LabelChange] = deque(maxlen=history)
        self._seq = 0

    def update(self, statuses: list[JointStatus], stamp_ns: int) -> list[LabelChange]:
        changes = []
        for status in statuses:
            before = self.current.get(status.joint)
            self.current[status.joint] = status
            if before is None or before.label != status.label:
                self._seq += 1
                change = LabelChange(self._seq, status.joint, status.window_end_ns or stamp_ns,
                                     before.label if before else "", status.label, status.level, status.message,
                                     status.confidence)
                self.changes.append(change)
                changes.append(change)
        return changes


def load_fusion(path: str | Path | None = None) -> tuple[Fusion, list[str] | None, str]:
    """(coefficients, joint names they belong to or None, where they came from).

    The shipped model's Eq. 12 coefficients (models/dcnn.json, key `fusion`, or `input.fusion`
    for a model on the residual input, whose page chart is still the seed paper's fused signal);
    Fusion() defaults when no model has been trained yet.
    """
    file = Path(path) if path else share_path(MODEL_INFO)
    if not file.is_file():
        if path:
            raise FileNotFoundError(f"model info {file} does not exist")
        return Fusion(), None, "Fusion() defaults (no models/dcnn.json yet)"
    try:
        info = json.loads(file.read_text())
        fusion = Fusion.from_dict(info["fusion"] if "fusion" in info else info["input"]["fusion"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{file}: no usable 'fusion' coefficients ({type(exc).__name__}: {exc})") from None
    names = next((info[k] for k in ("joints", "joint_names") if isinstance(info.get(k), list)), None)
    if names is not None and (len(names) != len(fusion.a) or not all(isinstance(n, str) for n in names)):
        names = None
    return fusion, names, str(file)


class FusedSampler:
    """Pairs /joint_states with /joint_commands by stamp and fuses the pairs (Eq. 12)."""

    def __init__(self, fusion: Fusion, fusion_joints: list[str] | None, rate_hz: float) -> None:
        self.fusion = fusion
        self.fusion_joints = fusion_joints
        self._decimator = Decimator.for_rate(rate_hz)
        self._commands: OrderedDict[int, bytes] = OrderedDict()
        self._states: OrderedDict[int, bytes] = OrderedDict()
        self._rows: list[tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray]] = []
        self.unusable = 0            # pairs whose joints could not be matched to the coefficients
        self.problem: str | None = None

    def add_state(self, cdr: bytes) -> None:
        stamp = header_stamp_ns(cdr)
        if stamp is None or not self._decimator.accept(stamp):
            return
        command = self._commands.pop(stamp, None)
        if command is not None:
            self._pair(stamp, cdr, command)
        else:
            _put(self._states, stamp, cdr)

    def add_command(self, cdr: bytes) -> None:
        stamp = header_stamp_ns(cdr)
        if stamp is None:
            return
        state = self._states.pop(stamp, None)
        if state is not None:
            self._pair(stamp, state, cdr)
        else:
            _put(self._commands, stamp, cdr)

    def _pair(self, stamp: int, state_cdr: bytes, command_cdr: bytes) -> None:
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        state = deserialize_message(state_cdr, JointState)
        command = deserialize_message(command_cdr, JointState)
        names = list(state.name)
        reference = dict(zip(command.name, command.position))
        if any(n not in reference for n in names) or len(state.effort) != len(names):
            self._unusable(f"/joint_commands lacks some of {names} or /joint_states has no effort")
            return
        order = names if self.fusion_joints is None else self.fusion_joints
        if len(order) != len(self.fusion.a) or any(n not in names for n in order):
            self._unusable(f"{len(self.fusion.a)} fusion coefficients for joints {names}")
            return
        index = [names.index(n) for n in order]
        self._rows.append((stamp, order, np.asarray(state.position)[index], np.array([reference[n] for n in order]),
                           np.asarray(state.effort)[index]))
        del self._rows[:-PENDING_LIMIT]

    def _unusable(self, why: str) -> None:
        self.unusable += 1
        self.problem = why

    def drain(self) -> dict | None:
        """Return the fused samples gathered since the last call, as a page message."""
        rows, self._rows = self._rows, []
        if not rows:
            return None
        sensor = np.stack([r[2] for r in rows], axis=-1)       # (J, T)
        reference = np.stack([r[3] for r in rows], axis=-1)
        torque = np.stack([r[4] for r in rows], axis=-1)
        fused = fuse(sensor, reference, torque, self.fusion)    # (J, C, T)
        return {"type": "fused", "joints": rows[-1][1], "channels": self.fusion.channels,
                "t": [r[0] / 1e9 for r in rows],
                "values": [[[float(f"{v:.5g}") for v in channel] for channel in joint] for joint in fused.tolist()]}


def _put(buffer: OrderedDict, stamp: int, cdr: bytes) -> None:
    buffer[stamp] = cdr
    while len(buffer) > PENDING_LIMIT:
        buffer.popitem(last=False)


class LiveStatus:
    """Thread-safe state of the page: fed by ROS callbacks, read by the page server."""

    def __init__(self, fusion: Fusion, fusion_joints: list[str] | None, fusion_source: str,
                 fused_rate_hz: float, history: int = 200) -> None:
        self._lock = threading.Lock()
        self.board = StatusBoard(history)
        self.sampler = FusedSampler(fusion, fusion_joints, fused_rate_hz)
        self.fusion_info = {"source": fusion_source, "mode": fusion.mode, "channels": fusion.channels,
                            "a": list(fusion.a), "b": list(fusion.b), "joints": fusion_joints,
                            "rate_hz": fused_rate_hz}
        self._status_dirty = False
        self._new_changes: list[LabelChange] = []
        self._confidence: dict[str, deque[tuple[float, float]]] = {}
        self._fused: deque[dict] = deque()
        self.label_messages = 0

    def on_fault_label(self, msg) -> None:
        """Take a diagnostic_msgs/DiagnosticArray from /fault_label."""
        statuses = [JointStatus.from_status(s) for s in msg.status]
        with self._lock:
            self.label_messages += 1
            self._new_changes += self.board.update(statuses, time_ns(msg.header.stamp))
            self._status_dirty = True
            for status in statuses:
                if status.confidence is not None and status.window_end_ns is not None:
                    history = self._confidence.setdefault(status.joint, deque())
                    history.append((status.window_end_ns / 1e9, status.confidence))
                    while history[-1][0] - history[0][0] > CONFIDENCE_HISTORY_S or history[0][0] > history[-1][0]:
                        history.popleft()

    def on_joint_states(self, cdr: bytes) -> None:
        with self._lock:
            self.sampler.add_state(cdr)

    def on_joint_commands(self, cdr: bytes) -> None:
        with self._lock:
            self.sampler.add_command(cdr)

    def _status_message(self) -> dict:
        return {"type": "status", "joints": [s.to_json() for s in self.board.current.values()]}

    def hello(self) -> dict:
        with self._lock:
            return {"type": "hello", "fusion": self.fusion_info, "labels": {label.code: label.name for label in LABELS},
                    "status": self._status_message(),
                    "changes": [c.to_json() for c in self.board.changes],
                    "confidence": {joint: list(h) for joint, h in self._confidence.items()},
                    "fused": list(self._fused)}

    def updates(self) -> list[dict]:
        with self._lock:
            out: list[dict] = [{"type": "change", "change": c.to_json()} for c in self._new_changes]
            self._new_changes = []
            if self._status_dirty:
                out.append(self._status_message())
                self._status_dirty = False
            fused = self.sampler.drain()
            if fused is not None:
                out.append(fused)
                self._fused.append(fused)
                while self._fused[-1]["t"][-1] - self._fused[0]["t"][0] > FUSED_HISTORY_S \
                        or self._fused[0]["t"][0] > self._fused[-1]["t"][-1]:
                    self._fused.popleft()
        return out

    def snapshot(self) -> dict:
        """Return the current statuses and the change log, for /state.json."""
        with self._lock:
            return {"status": [s.to_json() for s in self.board.current.values()],
                    "changes": [c.to_json() for c in self.board.changes], "fusion": self.fusion_info,
                    "label_messages": self.label_messages}
