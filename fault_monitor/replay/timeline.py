"""What the monitor said, per joint: the label changes of a replay, and its timeline picture.

`LabelChanges` keeps one entry per change of what a joint's /fault_label would say: the
debounced label, the labels it cannot be told from (`ambiguous_with`), the offset latch,
or the kind of verdict (classified, insufficient data, no reference, stale). Confidence
flickering around the threshold is not a change: a label only changes after `debounce`
confident windows, and that is what an operator sees. Entries are capped per joint (a
day-long bag with a flapping label stays readable); the cap is counted.

`plot_timeline` draws, per joint, the monitor's label over bag time and, when the bag has
/fault_truth, the truth under it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fault_monitor.labels import LABELS
from fault_monitor.scoring import Scorer
from fault_monitor.verdict import JointVerdict, State

MAX_CHANGES_PER_JOINT = 5000
CLASSIFYING = (State.CLASSIFIED, State.LOW_CONFIDENCE, State.SENSOR_ONLY)


def _kind(state: State) -> str:
    return "classified" if state in CLASSIFYING else state.value


class LabelChanges:
    def __init__(self, origin_ns: int = 0) -> None:
        self.origin_ns = origin_ns
        self.changes: dict[str, list[dict]] = {}
        self.dropped: dict[str, int] = {}
        self._last: dict[str, tuple] = {}

    def add(self, verdict: JointVerdict, stamp_ns: int) -> None:
        label = verdict.label.code if verdict.label else ""
        ambiguous = tuple(x.code for x in verdict.ambiguous_with)
        key = (label, ambiguous, verdict.latched, _kind(verdict.state))
        joint = verdict.joint
        if self._last.get(joint) == key:
            return
        self._last[joint] = key
        entries = self.changes.setdefault(joint, [])
        if len(entries) >= MAX_CHANGES_PER_JOINT:
            self.dropped[joint] = self.dropped.get(joint, 0) + 1
            return
        entries.append({"t_s": round((stamp_ns - self.origin_ns) / 1e9, 3), "stamp_ns": stamp_ns, "label": label,
                        "confidence": round(verdict.confidence, 3), "level": verdict.level.name,
                        "state": verdict.state.value, "ambiguous_with": list(ambiguous), "latched": verdict.latched,
                        "message": verdict.message})

    def to_dict(self) -> dict:
        return {"origin_ns": self.origin_ns, "changes": self.changes, "dropped": self.dropped}


def change_text(entry: dict) -> str:
    """One change as a line of the console and report.md."""
    label = entry["label"] or "-"
    extra = f", not told from {','.join(entry['ambiguous_with'])}" if entry["ambiguous_with"] else ""
    extra += ", latched" if entry["latched"] else ""
    return (f"{entry['t_s']:9.3f} s  {label:4s} {entry['level']:5s} conf {entry['confidence']:.2f}{extra}  "
            f"({entry['message']})")


def plot_timeline(scorer: Scorer, joints: tuple[str, ...], path: Path, title: str, origin_ns: int) -> None:
    """PNG: per joint, the monitor's label (red) and, where the bag has it, the truth (grey)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(joints), 1, figsize=(11, 1.25 * len(joints) + 0.8), sharex=True, squeeze=False)
    axes = axes[:, 0]
    end = max([t for p in scorer.predictions.values() for t, _ in p[-1:]] or [origin_ns])
    for ax, joint in zip(axes, joints):
        truth = scorer.truth.get(joint, [])
        if truth:
            xs = [(t - origin_ns) / 1e9 for t, _ in truth] + [(end - origin_ns) / 1e9]
            ys = [lab.class_id for _, lab in truth]
            ax.step(xs, ys + ys[-1:], where="post", color="black", lw=2.5, alpha=0.35, label="truth")
        preds = scorer.predictions.get(joint, [])
        if preds:
            xs = np.array([(t - origin_ns) / 1e9 for t, _ in preds])
            ys = np.array([lab.class_id if lab else np.nan for _, lab in preds], dtype=float)
            ax.step(xs, ys, where="post", color="tab:red", lw=1.2, label="monitor")
        ax.set_yticks(range(1, 11), [lab.code for lab in LABELS], fontsize=6)
        ax.set_ylim(0.5, 10.5)
        ax.set_ylabel(joint, fontsize=7, rotation=0, ha="right", va="center")
        ax.grid(axis="y", alpha=0.2)
    handles = [h for ax in axes for h in ax.get_legend_handles_labels()[0]]
    if handles:
        axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time in bag (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
