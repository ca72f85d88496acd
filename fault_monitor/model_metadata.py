"""After training: the operating point, the test-split scores, the metadata, the files.

The metadata (models/<name>.json, written by model_io.save_model beside the weights) says
what the weights mean: architecture, window N1, the input (model_input.InputSpec), the
observability thresholds, normalisation, data, training, operating point and scores.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.dataset import Dataset
from fault_monitor.labels import NUM_CLASSES
from fault_monitor.metrics import observability_summary, plot_curves, summarize
from fault_monitor.model_io import log_prior_of, save_model
from fault_monitor.training import History, TrainConfig, predict_logits
from fault_monitor.version import code_version
from fault_monitor.windows import WindowSet

ALPHAS = (0.0, 0.25, 0.5, 0.75, 1.0)


def choose_operating_point(model: torch.nn.Module, train: WindowSet, val: WindowSet) -> dict:
    """Prior re-weighting for real operation, chosen on the validation split.

    Training epochs are class-balanced, real operation is mostly healthy: the class prior
    (frequencies of the training labels) to the power alpha is added to the logits. alpha
    is the one of ALPHAS with the best macro-F1 on the validation windows in their natural
    proportions (it weighs false alarms, through precision, against missed faults).
    """
    counts = np.bincount(train.label, minlength=NUM_CLASSES).astype(np.float64) + 1.0
    prior = counts / counts.sum()
    logits = predict_logits(model, val)
    scores = {}
    for alpha in ALPHAS:
        summary = summarize(val.label, (logits + alpha * np.log(prior)).argmax(1))
        f1 = [m["f1"] or 0.0 for m in summary["per_class"].values()]
        scores[alpha] = (float(np.mean(f1)), summary["accuracy"], summary["per_class"]["F10"]["recall"])
    best = max(ALPHAS, key=lambda a: scores[a][0])
    return {"class_prior": prior.round(6).tolist(), "alpha": best, "chosen_by": "macro-F1 on validation windows",
            "validation": {str(a): {"macro_f1": round(v[0], 4), "accuracy": v[1], "healthy_recall": v[2]}
                           for a, v in scores.items()}}


def test_scores(model: torch.nn.Module, test: WindowSet, log_prior: np.ndarray) -> dict | None:
    if not len(test):
        return None
    logits = predict_logits(model, test)
    predicted = (logits + log_prior).argmax(1)
    summary = summarize(test.truth, predicted)
    summary["observability"] = observability_summary(test.truth, predicted, test.hidden)
    summary["raw_network"] = summarize(test.truth, logits.argmax(1))
    return summary


def describe_and_save(model: DCNN, dataset: Dataset, windows: WindowSet, history: History, config: TrainConfig,
                      hop: int, out: Path, command: str) -> dict:
    train, val, test = windows.of_split("train"), windows.of_split("val"), windows.of_split("test")
    operating_point = choose_operating_point(model, train, val)
    log_prior = log_prior_of(operating_point, out)
    spec = windows.spec
    meta = {
        "architecture": "DCNN", "window": model.window, "channels": spec.channels, "input": spec.to_dict(),
        "hop_train": hop, "sample_rate_hz": 1000, "joint_names": dataset.header.get("joint_names", []),
        "observability": windows.info.get("observability"),
        "normalisation": {"centre": model.mean.tolist(), "scale": model.std.tolist(),
                          "kind": "median/MAD, then asinh", "computed_on": f"{min(len(train), 4000)} training windows"},
        "protocol": dataset.protocol,
        "dataset": {"path": str(dataset.root), "seed": dataset.seed, "episodes": len(dataset),
                    "code_version": dataset.header.get("code_version"),
                    "windows": {"train": len(train), "val": len(val), "test": len(test)},
                    "split": windows.info.get("split"), "min_label_fraction": windows.info.get("min_label_fraction"),
                    "command_dropout": windows.info.get("command_dropout", 0.0)},
        "training": config.to_dict() | {"best_epoch": history.best_epoch, "stopped_early": history.stopped_early,
                                        "seconds": round(history.seconds, 1), "epochs_run": len(history.epochs)},
        "history": history.epochs,
        "operating_point": operating_point,
        "metrics": {"test": test_scores(model, test, log_prior)},
        "code_version": code_version(),
        "command": command,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    meta = save_model(model, out, meta)
    plot_curves(history.epochs, out.with_name(out.stem + "_training.png"),
                f"DCNN N1={model.window} {spec.kind}{' + context' if spec.context else ''} on {dataset.protocol} "
                f"(seed {config.seed})")
    return meta
