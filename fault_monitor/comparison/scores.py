"""The figures of a run's test predictions and what the physics can see.

Every figure is against the INJECTED truth (windows' `truth`), per class and balanced (the
mean of the ten recalls: the generalization test split is ~90 % healthy windows). Next to
them, from observability.py through metrics.observability_summary:
- observable: over windows whose truth has no indistinguishable twin in its window;
- set accuracy and mean set size: over fault windows, whether the truth lies in the predicted
  label's ambiguity set ({label} + ambiguous_with, what the monitor publishes), and its size.

The ceiling those twins set is metrics.ceiling, shared with `evaluate`.
"""

from __future__ import annotations

import numpy as np

from fault_monitor.labels import CODES, NUM_CLASSES
from fault_monitor.metrics import observability_summary, observable_windows, summarize


def figures(truth: np.ndarray, predicted: np.ndarray, hidden: np.ndarray) -> dict:
    """Plain, observable and set-valued figures of predicted class indices."""
    plain = summarize(truth, predicted)
    seen = observability_summary(truth, predicted, hidden)
    observable = observable_windows(truth, hidden)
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
