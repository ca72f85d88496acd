"""Classification metrics, tables and plots shared by train, evaluate and the benches."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fault_monitor.labels import CODES, LABELS, NUM_CLASSES


def confusion_matrix(truth: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """(10, 10) counts: rows true class index, columns predicted."""
    cm = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)
    np.add.at(cm, (np.asarray(truth), np.asarray(predicted)), 1)
    return cm


def summarize(truth: np.ndarray, predicted: np.ndarray) -> dict:
    """Overall and balanced accuracy, per-class precision/recall/F1/support, confusion matrix."""
    cm = confusion_matrix(truth, predicted)
    support = cm.sum(axis=1)
    predicted_count = cm.sum(axis=0)
    tp = np.diag(cm)
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(predicted_count > 0, tp / predicted_count, np.nan)
        recall = np.where(support > 0, tp / support, np.nan)
        f1 = np.where(precision + recall > 0, 2 * precision * recall / (precision + recall), np.nan)
    per_class = {code: {"precision": _f(precision[i]), "recall": _f(recall[i]), "f1": _f(f1[i]),
                        "support": int(support[i])} for i, code in enumerate(CODES)}
    return {"windows": int(cm.sum()), "accuracy": _f(tp.sum() / max(cm.sum(), 1)),
            "balanced_accuracy": _f(np.nanmean(recall)), "per_class": per_class, "confusion": cm.tolist()}


def _f(x: float) -> float | None:
    return None if not np.isfinite(x) else round(float(x), 6)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.2f}"


def per_class_table(summary: dict) -> str:
    rows = ["| class | name | precision % | recall % | F1 % | windows |", "|---|---|---|---|---|---|"]
    for label in LABELS:
        m = summary["per_class"][label.code]
        rows.append(f"| {label.code} | {label.name} | {_pct(m['precision'])} | {_pct(m['recall'])} | "
                    f"{_pct(m['f1'])} | {m['support']} |")
    rows.append(f"| all | accuracy {_pct(summary['accuracy'])} %, balanced {_pct(summary['balanced_accuracy'])} % |"
                f" | | | {summary['windows']} |")
    return "\n".join(rows)


def confusion_table(summary: dict) -> str:
    cm = np.asarray(summary["confusion"])
    rows = ["| true \\ predicted | " + " | ".join(CODES) + " |", "|---" * (NUM_CLASSES + 1) + "|"]
    for i, code in enumerate(CODES):
        rows.append(f"| **{code}** | " + " | ".join(str(v) for v in cm[i]) + " |")
    return "\n".join(rows)


def plot_confusion(summary: dict, path: str | Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = np.asarray(summary["confusion"], dtype=float)
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(NUM_CLASSES):
        for j in range(NUM_CLASSES):
            if cm[i, j]:
                ax.text(j, i, f"{100 * norm[i, j]:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xticks(range(NUM_CLASSES), CODES)
    ax.set_yticks(range(NUM_CLASSES), CODES)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_curves(epochs: list[dict], path: str | Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [e["epoch"] for e in epochs]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.plot(x, [e["train_loss"] for e in epochs], label="train")
    a.plot(x, [e["val_loss"] for e in epochs], label="validation")
    a.set_xlabel("epoch")
    a.set_ylabel("cross-entropy")
    a.legend()
    b.plot(x, [e["train_acc"] for e in epochs], label="train")
    b.plot(x, [e["val_acc"] for e in epochs], label="validation")
    b.set_xlabel("epoch")
    b.set_ylabel("accuracy")
    b.legend()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def observable_windows(truth: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """(N,) bool: the windows whose truth is healthy or has no indistinguishable twin (observability.py)."""
    from fault_monitor.observability import set_masks

    truth = np.asarray(truth)
    return (truth == NUM_CLASSES - 1) | (set_masks(truth, hidden).sum(axis=1) == 1)


def ceiling(truth: np.ndarray, label: np.ndarray, joint: np.ndarray) -> dict:
    """Return the best plain and balanced accuracy when twins (same joint, same canonical label) look alike.

    Where twins are identical in distribution (a sensor offset on shoulder_joint is F10 there),
    no classifier can tell their windows apart: per group of windows sharing a joint and a
    canonical label (`label`, the twin the classifier is trained to say), the best single answer
    scores that group's most frequent truth. Summed over groups: the highest plain accuracy any
    classifier can reach; the balanced ceiling credits each group to the class that gains most
    recall.
    """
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


def observability_summary(truth: np.ndarray, predicted: np.ndarray, hidden: np.ndarray) -> dict:
    """Scores that know what the physics can see (observability.py), next to the plain ones.

    observable balanced: balanced accuracy over windows whose truth is healthy or has no
    indistinguishable twin in its window; set accuracy: over windows whose truth is a fault,
    the share whose truth lies in the predicted label's ambiguity set, and that set's mean size.
    """
    from fault_monitor.observability import set_masks

    truth = np.asarray(truth)
    predicted = np.asarray(predicted)
    observable = observable_windows(truth, hidden)
    predicted_sets = set_masks(predicted, hidden)
    fault = truth != NUM_CLASSES - 1
    covered = predicted_sets[np.arange(truth.size), truth]
    seen = summarize(truth[observable], predicted[observable])
    return {
        "observable_windows": int(observable.sum()),
        "observable_balanced_accuracy": seen["balanced_accuracy"],
        "observable_per_class_recall": {c: m["recall"] for c, m in seen["per_class"].items()},
        "set_accuracy": _f(covered[fault].mean()) if fault.any() else None,
        "mean_set_size": _f(predicted_sets[fault].sum(axis=1).mean()) if fault.any() else None,
        "hidden_share_of_fault_windows": _f((~observable[fault]).mean()) if fault.any() else None,
    }


def hidden_share_by_joint(truth: np.ndarray, hidden: np.ndarray, joint: np.ndarray,
                          names: list[str]) -> dict[str, dict[str, float | None]]:
    """Per joint and fault class: the share of its windows whose truth has an indistinguishable twin.

    The per-joint observability table of README and the model card, measured on a dataset's
    windows (observability.py decides per window), not written by hand.
    """
    from fault_monitor.observability import set_masks

    truth, joint = np.asarray(truth), np.asarray(joint)
    twins = set_masks(truth, hidden).sum(axis=1) > 1
    table = {}
    for j in sorted(set(joint.tolist())):
        name = names[j] if j < len(names) else str(j)
        row = {}
        for i, code in enumerate(CODES[:-1]):
            sel = (joint == j) & (truth == i)
            row[code] = _f(twins[sel].mean()) if sel.any() else None
        table[name] = row
    return table


def hidden_share_table(table: dict[str, dict[str, float | None]]) -> str:
    """Return the per-joint table as markdown: % of each class's windows the physics cannot tell apart."""
    codes = list(CODES[:-1])
    lines = ["| joint | " + " | ".join(codes) + " |", "|---|" + "---|" * len(codes)]
    for name, row in table.items():
        cells = ["–" if row[c] is None else f"{100 * row[c]:.0f}" for c in codes]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def healthy_claims(truth: np.ndarray, predicted: np.ndarray, episode: np.ndarray, start: np.ndarray) -> dict:
    """Healthy windows called a fault: on a healthy arm, or beside a joint faulty in the same window.

    The two are different products: the first is a false alarm on an arm with nothing wrong, the
    second a bystander claim that the monitor's tracker holds (pipeline/tracker.py).
    """
    healthy = np.asarray(truth) == NUM_CLASSES - 1
    key = np.asarray(episode).astype(np.int64) * (int(np.max(start, initial=0)) + 1) + np.asarray(start)
    _, same_time = np.unique(key, return_inverse=True)
    beside_fault = np.bincount(same_time, weights=~healthy)[same_time] > 0
    claimed = healthy & (np.asarray(predicted) != NUM_CLASSES - 1)
    return {"healthy_arm": {"windows": int((healthy & ~beside_fault).sum()),
                            "called_a_fault": int((claimed & ~beside_fault).sum())},
            "beside_a_fault": {"windows": int((healthy & beside_fault).sum()),
                               "called_a_fault": int((claimed & beside_fault).sum())}}


def recall_text(recall: dict[str, float | None]) -> str:
    """'F1 98.6, F2 97.2, ...': per-class recall in % as the reports print it ('–': no such window)."""
    return ", ".join(f"{c} {'–' if r is None else f'{100 * r:.1f}'}" for c, r in recall.items())


def script_lines(summary: dict, observable: dict | None) -> list[str]:
    """Return the lines `evaluate` prints for scripts (one figure each, fixed wording)."""
    lines = [f"balanced {_pct(summary['balanced_accuracy'])} %"]
    if observable is not None:
        lines.append(f"observable balanced {_pct(observable['observable_balanced_accuracy'])} %")
        size = observable["mean_set_size"]
        lines.append(f"set accuracy {_pct(observable['set_accuracy'])} %, mean set size "
                     f"{'–' if size is None else f'{size:.3f}'}")
        if observable.get("ceiling"):
            lines.append(f"balanced ceiling {_pct(observable['ceiling']['balanced_accuracy'])} % "
                         "(the best any classifier can reach where twins look alike)")
    return lines
