"""Per-joint label tracking: debounce, state, what the label cannot be told from, the offset latch.

A joint's label changes after `debounce` consecutive confident windows agree on a new one;
a window below the confidence threshold, or an incomplete one, breaks the run.

The offset latch. Where a sensor offset leaves no trace once its onset has passed
(observability.py: shoulder_joint always, wrist3_joint, wrist2_joint and wrist1_joint with
little payload), the classifier sees it only while the onset (a position jump no velocity
explains) is inside its window, and says its invisible twin afterwards (F10 for F2, F6 for
F8). When the label becomes F2 or F8 on a joint whose offset is hidden, the tracker latches
it: while the windows say the twin, the label stays. The latch clears
  - when a position jump of the opposite sign and similar size (0.5x..2x) arrives: the
    offset went away (a recalibration, a reconnect);
  - when the windows confidently agree on a label that is neither the latched one nor its
    twin (another fault) for `debounce` hops;
  - on a restart of the data source, or on request (`clear_latches`, the monitor's
    ~/clear_latched service).
It never latches an offset within RECOVERY_NS (2 s) of a sensor-malfunction label: a frozen
encoder that recovers jumps to the joint's true position, which looks like an offset's onset
and is not one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fault_monitor.labels import HEALTHY, LABELS, FaultKind, FaultLabel
from fault_monitor.observability import ambiguity_set, canonical
from fault_monitor.verdict import State


RECOVERY_NS = 2_000_000_000   # after a sensor-malfunction label, a jump is the encoder recovering


@dataclass
class JointTrack:
    current: FaultLabel | None = None
    since_ns: int = 0
    candidate: FaultLabel | None = None
    run: int = 0
    hidden: np.ndarray | None = None       # hidden modes of the latest classified window
    latched: FaultLabel | None = None
    latched_jump: float = 0.0              # the onset jump that the latch belongs to (rad)
    last_jump: float = 0.0                 # the latest significant jump (rad)
    malfunction_ns: int | None = None      # the latest hop whose label was a sensor malfunction


@dataclass(frozen=True)
class Decision:
    state: State
    label: FaultLabel | None
    raw: FaultLabel | None
    confidence: float
    ambiguous_with: tuple[FaultLabel, ...]
    latched: bool
    since_ns: int
    probabilities: tuple[float, ...] = ()


class Tracker:
    def __init__(self, joints: int, debounce: int, confidence_threshold: float) -> None:
        self.debounce = debounce
        self.confidence_threshold = confidence_threshold
        self.tracks = [JointTrack() for _ in range(joints)]

    def reset(self) -> None:
        self.tracks = [JointTrack() for _ in self.tracks]

    def clear_latches(self) -> int:
        cleared = sum(t.latched is not None for t in self.tracks)
        for t in self.tracks:
            t.latched = None
        return cleared

    def classified(self, j: int, probabilities: np.ndarray, hidden: np.ndarray, commands: bool, jump: float,
                   stamp_ns: int) -> Decision:
        track = self.tracks[j]
        k = int(np.argmax(probabilities))
        raw, confidence = LABELS[k], float(probabilities[k])
        track.hidden = hidden
        self._watch_jump(track, jump)
        confident = confidence >= self.confidence_threshold
        said = raw
        if track.latched is not None and confident:
            if raw is canonical(track.latched, hidden) or raw is track.latched:
                said = track.latched   # the window agrees with the latch (it cannot see the offset)
        if confident and said is track.candidate:
            track.run += 1
        elif confident:
            track.candidate, track.run = said, 1
        else:
            track.run = 0
        if track.current is not None and track.current.sensor is FaultKind.MALFUNCTION:
            track.malfunction_ns = stamp_ns
        if track.run >= self.debounce and said is not track.current:
            track.current, track.since_ns = said, stamp_ns
            self._maybe_latch(track, hidden, stamp_ns)
        if track.latched is not None and track.current is not track.latched:
            track.latched = None   # another fault, agreed on for `debounce` windows
        state = (State.SENSOR_ONLY if not commands else State.CLASSIFIED) if confident else State.LOW_CONFIDENCE
        return Decision(state, track.current, raw, confidence, self._ambiguous(track), track.latched is not None,
                        track.since_ns, tuple(float(x) for x in probabilities))

    def not_classified(self, j: int, state: State) -> Decision:
        track = self.tracks[j]
        track.run = 0
        return Decision(state, track.current, None, 0.0, (), track.latched is not None, track.since_ns)

    def _watch_jump(self, track: JointTrack, jump: float) -> None:
        if not jump:
            return
        if track.latched is not None and track.latched_jump and np.sign(jump) == -np.sign(track.latched_jump) \
                and 0.5 <= abs(jump) / abs(track.latched_jump) <= 2.0:
            track.latched = None   # the offset went away
            if track.current is not None and track.current.sensor is FaultKind.OFFSET:
                track.candidate, track.run = None, 0
        track.last_jump = jump

    def _maybe_latch(self, track: JointTrack, hidden: np.ndarray, stamp_ns: int) -> None:
        label = track.current
        if label is None or label.sensor is not FaultKind.OFFSET:
            return
        if track.malfunction_ns is not None and stamp_ns - track.malfunction_ns <= RECOVERY_NS:
            return   # the jump is a frozen encoder catching up with the joint (it recovered), not an onset
        if hidden[5]:   # the offset will be invisible once its onset leaves the window
            track.latched, track.latched_jump = label, track.last_jump

    @staticmethod
    def _ambiguous(track: JointTrack) -> tuple[FaultLabel, ...]:
        label = track.current
        if label is None or label is HEALTHY or track.latched is not None or track.hidden is None:
            return ()
        return tuple(other for other in ambiguity_set(label, track.hidden) if other is not label)
