"""The figures of a run's test predictions, what the physics can see, and the ceiling it sets.

Every figure is against the INJECTED truth (windows' `truth`), per class and balanced (the
mean of the ten recalls: the generalization test split is ~90 % healthy windows). Next to
them, from observability.py through metrics.observability_summary:
- observable: over windows whose truth has no indistinguishable twin in its window;
- set accuracy and mean set size: over fault windows, whether the truth lies in the predicted
  label's ambiguity set ({label} + ambiguous_with, what the monitor publishes), and its size.

`ceiling`: where twins are identical in distribution (a sensor offset on shoulder_joint is
F10 there), no classifier can tell their windows apart; per group of windows sharing a
joint and a canonical label (the twin the classifier is trained to say), the best single
answer scores that group's most frequent truth. Summed over groups: the highest plain
accuracy any classifier can reach; the balanced ceiling picks per group the class that
gains most recall.
"""

from __future__ import annotations

import numpy as np

from fault_monitor.labels import CODES, HEALTHY, NUM_CLASSES
from fault_monitor.metrics import observability_summary, summarize
from fault_monitor.observability import set_masks


def observable_mask(truth: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Windows whose truth the physics can tell apart (healthy, or a singleton ambiguity set)."""
    return (truth == HEALTHY.index) | (set_masks(truth, hidden).sum(axis=1) == 1)


def figures(truth: np.ndarray, predicted: np.ndarray, hidden: np.ndarray) -> dict:
    """Plain, observable and set-valued figures of predicted class indices."""
    plain = summarize(truth, predicted)
    seen = observability_summary(truth, predicted, hidden)
    observable = observable_mask(truth, hidden)
    return {
        "windows": plain["windows"], "accuracy": plain["accuracy"], "balanced_accuracy": plain["balanced_accuracy"],
        "recall": {c: plain["per_class"][c]["recall"] for c in CODES},
        "support": {c: plain["per_class"][c]["support"] for c in CODES},
        "observable_windows": seen["observable_windows"],
        "observable_accuracy": round(float((predicted[observable] == truth[observable]).mean()), 6)
        if observable.any() else None,
        "observable_balanced_accuracy": seen["observable_balanced_accuracy"],
        "observable_recall": seen["observable_per_class_recall"],
        "set_accuracy": seen["set_accuracy"], "mean_set_size": seen["mean_set_size"],
        "hidden_share_of_fault_windows": seen["hidden_share_of_fault_windows"],
        "confusion": plain["confusion"],
    }


def prediction_figures(predictions: dict[str, np.ndarray], log_prior: np.ndarray | None = None) -> dict:
    """figures() of saved predictions (probabilities, truth, hidden), optionally re-weighted by a class prior."""
    p = predictions["probabilities"].astype(np.float64)
    scores = np.log(np.maximum(p, 1e-30)) + (log_prior if log_prior is not None else 0.0)
    return figures(predictions["truth"], scores.argmax(axis=1), predictions["hidden"])


def ceiling(truth: np.ndarray, label: np.ndarray, joint: np.ndarray) -> dict:
    """Return the best plain and balanced accuracy when twins (same joint, same canonical label) look alike."""
    groups: dict[tuple[int, int], np.ndarray] = {}
    for j, lab, t in zip(joint.tolist(), label.tolist(), truth.tolist()):
        groups.setdefault((j, lab), np.zeros(NUM_CLASSES, dtype=np.int64))[t] += 1
    support = np.bincount(truth, minlength=NUM_CLASSES).astype(np.float64)
    best_plain = sum(int(counts.max()) for counts in groups.values())
    credited = np.zeros(NUM_CLASSES)
    for counts in groups.values():
        gain = np.where(support > 0, counts / np.maximum(support, 1), -1.0)
        credited[int(gain.argmax())] += counts[int(gain.argmax())]
    present = support > 0
    twins = sorted({(j, int(t)) for (j, lab), counts in groups.items() for t in np.flatnonzero(counts) if t != lab})
    return {"accuracy": round(best_plain / max(len(truth), 1), 6),
            "balanced_accuracy": round(float((credited[present] / support[present]).mean()), 6),
            "hidden_windows": int((truth != label).sum()), "windows": int(len(truth)),
            "hidden_classes_by_joint": [(j, CODES[t]) for j, t in twins]}


def by_joint(predictions: dict[str, np.ndarray], joints: int) -> dict:
    """Accuracy per target joint and recall per joint and class (against the truth)."""
    truth, joint = predictions["truth"], predictions["joint"]
    predicted = predictions["probabilities"].argmax(axis=1)
    accuracy, recall = [], []
    for j in range(joints):
        sel = joint == j
        accuracy.append(float((predicted[sel] == truth[sel]).mean()) if sel.any() else None)
        recall.append([float((predicted[sel & (truth == c)] == c).mean()) if (sel & (truth == c)).any() else None
                       for c in range(NUM_CLASSES)])
    return {"accuracy": accuracy, "recall": recall}
