"""Scoring a label stream against the injected truth: detections, delays, false alarms.

Used by `demo` (live), `replay` (bags) and bench/bench_monitor.py, so every figure the
project quotes is computed the same way.

- A fault EVENT is a period during which one joint's truth is one fault label.
- It is DETECTED when the monitor's debounced label for that joint equals the truth at a
  hop inside the period; the DELAY is that hop's stamp minus the onset. The first fault label
  of any class on that joint in the period, and when (`first_label`, `first_label_ms`), tell a
  fault found late from one flagged in time but first named by a twin (a sensor gain for an offset).
- A FALSE ALARM is a change of the debounced label to a fault label the truth does not
  have at that moment, outside the settling time after a truth change (a label lagging a
  transition by up to one window plus the debounce is not an alarm, it is latency).
- ACCURACY is the fraction of hops whose debounced label equals the truth, counted outside
  the settling times.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import asdict, dataclass, field

import numpy as np

from fault_monitor.labels import HEALTHY, FaultLabel, get_label

MS = 1_000_000


@dataclass
class FaultEvent:
    joint: str
    label: str
    onset_ns: int
    end_ns: int | None = None
    detected: bool = False
    delay_ms: float | None = None
    first_label: str | None = None   # the first fault label the monitor gave in the period
    first_label_ms: float | None = None   # ... and its delay after the onset


@dataclass
class FalseAlarm:
    joint: str
    stamp_ns: int
    predicted: str
    truth: str


@dataclass
class ScoreReport:
    events: list[FaultEvent] = field(default_factory=list)
    false_alarms: list[FalseAlarm] = field(default_factory=list)
    hops_scored: int = 0
    hops_correct: int = 0
    per_joint: dict[str, dict[str, int]] = field(default_factory=dict)
    settle_ms: float = 0.0
    origin_ns: int = 0          # the first truth stamp: times in text() are relative to it

    @property
    def accuracy(self) -> float:
        return self.hops_correct / self.hops_scored if self.hops_scored else float("nan")

    def to_dict(self) -> dict:
        return asdict(self) | {"accuracy": self.accuracy}

    def text(self) -> str:
        lines = [f"{'joint':16s} {'fault':6s} {'onset s':>9s} {'detected':>9s} {'delay ms':>9s}"]
        for e in self.events:
            delay = f"{e.delay_ms:.0f}" if e.delay_ms is not None else "-"
            lines.append(f"{e.joint:16s} {e.label:6s} {(e.onset_ns - self.origin_ns) / 1e9:9.3f} "
                         f"{'yes' if e.detected else 'NO':>9s} "
                         f"{delay:>9s}" + ("" if e.detected or not e.first_label else f"  (said {e.first_label})"))
        detected = sum(e.detected for e in self.events)
        accuracy = (f"label accuracy {100 * self.accuracy:.1f} % of {self.hops_scored} hops "
                    f"(outside {self.settle_ms:.0f} ms after each change)" if self.hops_scored
                    else "label accuracy: no hop scored (no debounced label outside the settling times)")
        lines.append(f"detected {detected}/{len(self.events)} faults; false alarms: {len(self.false_alarms)}; "
                     + accuracy)
        for fa in self.false_alarms[:10]:
            at_s = (fa.stamp_ns - self.origin_ns) / 1e9
            lines.append(f"  false alarm: {fa.joint} said {fa.predicted} at {at_s:.3f} s (truth {fa.truth})")
        return "\n".join(lines)


class Scorer:
    """Collects truth changes and monitor labels per joint, then scores them."""

    def __init__(self, settle_ms: float = 1500.0) -> None:
        self.settle_ns = int(settle_ms * MS)
        self.truth: dict[str, list[tuple[int, FaultLabel]]] = {}
        self.predictions: dict[str, list[tuple[int, FaultLabel | None]]] = {}

    def add_truth(self, joint: str, stamp_ns: int, label: FaultLabel) -> None:
        """Truth of `joint` from stamp_ns on (repeats of the same label are ignored)."""
        timeline = self.truth.setdefault(joint, [])
        if not timeline or timeline[-1][1] is not label:
            if timeline and stamp_ns < timeline[-1][0]:
                return  # an older periodic message: the timeline already knows better
            timeline.append((stamp_ns, label))

    def add_truth_series(self, joint: str, stamps_ns: np.ndarray, class_ids: np.ndarray) -> None:
        """Truth from a per-sample label array (a simulated episode's `label` column)."""
        for i in np.flatnonzero(np.diff(class_ids, prepend=class_ids[0] - 1)):
            self.add_truth(joint, int(stamps_ns[i]), get_label(int(class_ids[i])))

    def add_prediction(self, joint: str, stamp_ns: int, label: FaultLabel | None) -> None:
        self.predictions.setdefault(joint, []).append((stamp_ns, label))

    def truth_at(self, joint: str, stamp_ns: int) -> tuple[FaultLabel, int] | None:
        """Return the truth at stamp_ns and when it began (None before the first truth)."""
        timeline = self.truth.get(joint, [])
        i = bisect_right([t for t, _ in timeline], stamp_ns) - 1
        return (timeline[i][1], timeline[i][0]) if i >= 0 else None

    def report(self) -> ScoreReport:
        firsts = [timeline[0][0] for timeline in self.truth.values() if timeline]
        report = ScoreReport(settle_ms=self.settle_ns / MS, origin_ns=min(firsts) if firsts else 0)
        for joint, timeline in self.truth.items():
            for i, (onset, label) in enumerate(timeline):
                if label.is_fault:
                    end = timeline[i + 1][0] if i + 1 < len(timeline) else None
                    report.events.append(FaultEvent(joint, label.code, onset, end))
        events_by_joint: dict[str, list[FaultEvent]] = {}
        for e in report.events:
            events_by_joint.setdefault(e.joint, []).append(e)
        for joint, predictions in self.predictions.items():
            stats = report.per_joint.setdefault(joint, {"hops": 0, "correct": 0})
            previous: FaultLabel | None = None
            for stamp, label in sorted(predictions, key=lambda p: p[0]):
                truth = self.truth_at(joint, stamp)
                if truth is None:
                    previous = label
                    continue
                true_label, since = truth
                settled = stamp - since >= self.settle_ns
                for e in events_by_joint.get(joint, []):
                    inside = e.onset_ns <= stamp and (e.end_ns is None or stamp < e.end_ns)
                    if inside and label is not None and label.is_fault and e.first_label is None:
                        e.first_label, e.first_label_ms = label.code, (stamp - e.onset_ns) / MS
                    if inside and not e.detected and label is not None and label.code == e.label:
                        e.detected, e.delay_ms = True, (stamp - e.onset_ns) / MS
                if label is not previous and label is not None and label.is_fault and label is not true_label \
                        and settled:
                    report.false_alarms.append(FalseAlarm(joint, stamp, label.code, true_label.code))
                previous = label
                if settled and label is not None:
                    stats["hops"] += 1
                    stats["correct"] += int(label is true_label)
        report.hops_scored = sum(s["hops"] for s in report.per_joint.values())
        report.hops_correct = sum(s["correct"] for s in report.per_joint.values())
        report.events.sort(key=lambda e: (e.onset_ns, e.joint))
        return report


__all__ = ["FalseAlarm", "FaultEvent", "HEALTHY", "ScoreReport", "Scorer"]
