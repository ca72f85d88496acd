"""`evaluate`: score a model on any generated dataset, with what the physics can see.

    evaluate --model models/dcnn.pt --data data/test_set --split all --out results/eval

Windows are cut exactly as in training (the model's N1 and input, the given hop), each with
its hidden modes (observability.py). Prints per-class precision/recall/F1 and the confusion
matrix against the injected truth, per-joint recall, and for scripts these lines:

    balanced <x> %                               every window, against the injected truth
    observable balanced <x> %                    windows whose truth the physics can tell apart
    set accuracy <x> %, mean set size <y>        fault windows: truth within {label} + ambiguous_with
    balanced ceiling <x> % (...)                 the highest balanced any classifier can reach on these
                                                 windows, twins looking alike (metrics.ceiling)

Beside them (not a script line): the same figures for the labels as the monitor counts each window
(observability.window_label: a sensor offset claim that the window's own data exclude reads as its
healthy twin, as the tracker reads it before any hold).

`--no-commands` scores the sensor-side diagnosis alone (every window without /joint_commands).
Writes metrics.json, confusion.md (tables) and confusion.png with --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.labels import HEALTHY, alpha_refusal
from fault_monitor.metrics import (ceiling, confusion_table, healthy_claims, hidden_share_by_joint, hidden_share_table,
                                   observability_summary, per_class_table, plot_confusion, recall_text, script_lines,
                                   summarize)
from fault_monitor.model_io import LoadedModel, ModelLoadError, describe_operating_point, load_model, probabilities
from fault_monitor.observability import window_labels
from fault_monitor.output_paths import OutputPathError, prepare_directory
from fault_monitor.windows import SPLIT_CODES, WindowSet, assign_visibility, build_windows


def predict(model: LoadedModel, windows: WindowSet, batch: int = 512, operating_point: bool = True) -> np.ndarray:
    out = np.empty(len(windows), dtype=np.int64)
    prior = model.log_prior if operating_point else None
    for s in range(0, len(windows), batch):
        idx = np.arange(s, min(s + batch, len(windows)))
        out[idx] = probabilities(model.logits(windows.batch(idx)), prior).argmax(1)
    return out


def evaluate(model: LoadedModel, data: Path, split: str = "all", hop: int = 64, operating_point: bool = True,
             commands: bool = True) -> tuple[dict, WindowSet, np.ndarray]:
    dataset = Dataset(data)
    windows = build_windows(dataset, model.window, hop, model.spec, observability=model.observability)
    if split != "all":
        windows = windows.of_split(split)
    if not len(windows):
        raise DatasetError(f"{data}: no windows in split {split!r}")
    if not commands:
        windows.commands[:] = False
        assign_visibility(windows, model.observability)
    predicted = predict(model, windows, operating_point=operating_point)
    summary = summarize(windows.truth, predicted)
    if model.spec.kind == "residual":
        summary["observability"] = observability_summary(windows.truth, predicted, windows.hidden)
        summary["observability"]["hidden_share_by_joint"] = hidden_share_by_joint(
            windows.truth, windows.hidden, windows.joint, list(dataset.header.get("joint_names", [])))
        summary["observability"]["ceiling"] = ceiling(windows.truth, windows.label, windows.joint)
        summary["monitor_window_labels"] = observability_summary(
            windows.truth, window_labels(predicted, windows.hidden), windows.hidden)
    point = model.meta.get("operating_point")
    summary["healthy_claims"] = healthy_claims(windows.truth, predicted, windows.episode, windows.start)
    summary["operating_point"] = (point or {}).get("alpha") if operating_point else None
    summary["operating_point_classes"] = describe_operating_point(point) if operating_point else "raw network"
    names = dataset.header.get("joint_names", [])
    faults = windows.truth != HEALTHY.index
    summary["fault_recall_by_joint"] = {
        (names[j] if j < len(names) else str(j)): round(float((predicted[sel] == windows.truth[sel]).mean()), 6)
        for j in sorted(set(windows.joint.tolist())) if (sel := faults & (windows.joint == j)).any()}
    summary["dataset"] = {"path": str(data), "protocol": dataset.protocol, "seed": dataset.seed,
                          "episodes": len(dataset), "split": split, "hop": hop, "commands": commands}
    summary["model"] = {"path": str(model.path), "model_id": model.model_id}
    return summary, windows, predicted


def report_text(summary: dict) -> str:
    parts = [per_class_table(summary), "", confusion_table(summary), "",
             "fault recall by joint: " + json.dumps(summary["fault_recall_by_joint"])]
    claims = summary.get("healthy_claims")
    if claims:
        arm, beside = claims["healthy_arm"], claims["beside_a_fault"]
        parts += ["", f"healthy windows called a fault: {arm['called_a_fault']} of {arm['windows']} on a healthy arm, "
                      f"{beside['called_a_fault']} of {beside['windows']} beside a faulty joint"]
    observable = summary.get("observability")
    if observable:
        parts += ["", "observable recall per class: " + recall_text(observable["observable_per_class_recall"])]
        if observable.get("hidden_share_by_joint"):
            parts += ["", "% of each fault class's windows with an indistinguishable twin (observability.py):",
                      hidden_share_table(observable["hidden_share_by_joint"])]
    read = summary.get("monitor_window_labels")
    if read:
        balanced, covered = 100 * read["observable_balanced_accuracy"], 100 * read["set_accuracy"]
        parts += ["", "as the monitor counts each window (observability.window_label: offset claims the data exclude "
                      f"read as their healthy twin): observable balanced {balanced:.2f} %, set accuracy {covered:.2f} %"
                      f", observable recall per class {recall_text(read['observable_per_class_recall'])}"]
    return "\n".join(parts + [""] + script_lines(summary, observable))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped model)")
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--split", choices=["all", *SPLIT_CODES], default="all")
    parser.add_argument("--hop", type=int, default=64)
    parser.add_argument("--out", type=Path, default=None, help="directory for metrics.json, confusion.{md,png}")
    parser.add_argument("--raw", action="store_true", help="the network's own softmax, without the operating point")
    parser.add_argument("--alpha", type=float, default=None,
                        help="operating point: the class prior to this power, in [0, 4] (default: the model's own)")
    parser.add_argument("--no-commands", action="store_true",
                        help="score the sensor-side diagnosis: every window without /joint_commands")
    args = parser.parse_args(argv)
    if args.hop < 1:
        parser.error("--hop must be >= 1")
    if alpha_refusal("--alpha", args.alpha):
        parser.error(alpha_refusal("--alpha", args.alpha))
    if args.alpha is not None and args.raw:
        parser.error("--raw is --alpha 0: give one of them")
    try:
        if args.out:
            prepare_directory(args.out, "--out", create=False)   # refused before the evaluation, not after it
        Dataset(args.data)    # a missing or damaged dataset is refused before the weights (and torch) load
        model = load_model(args.model)
        if args.alpha is not None:
            model.set_alpha(args.alpha)
        summary, _, _ = evaluate(model, args.data, args.split, args.hop, operating_point=not args.raw,
                                 commands=not args.no_commands)
    except (ModelLoadError, DatasetError, OutputPathError) as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    text = f"operating point: {summary['operating_point_classes']}\n" + report_text(summary)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
        (args.out / "confusion.md").write_text(text + "\n")
        plot_confusion(summary, args.out / "confusion.png",
                       f"{model.model_id} on {args.data.name} ({summary['dataset']['protocol']}, {args.split})")
        print(f"wrote {args.out}/metrics.json, confusion.md, confusion.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
