"""`evaluate`: score a model on any generated dataset.

    evaluate --model models/dcnn.pt --data data/test_set --split all --out results/eval

Prints overall and balanced accuracy and per-class precision/recall/F1; writes
metrics.json, confusion.md (table) and confusion.png, plus per-joint recall of faults.
Windows are cut exactly as in training (the model's N1 and fusion, the given hop).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.labels import HEALTHY
from fault_monitor.metrics import confusion_table, per_class_table, plot_confusion, summarize
from fault_monitor.model_io import LoadedModel, ModelLoadError, load_model
from fault_monitor.windows import SPLIT_CODES, WindowSet, build_windows


def predict(model: LoadedModel, windows: WindowSet, batch: int = 512, operating_point: bool = True) -> np.ndarray:
    out = np.empty(len(windows), dtype=np.int64)
    for s in range(0, len(windows), batch):
        idx = np.arange(s, min(s + batch, len(windows)))
        out[idx] = model.predict_proba(windows.batch(idx), operating_point).argmax(1)
    return out


def evaluate(model: LoadedModel, data: Path, split: str = "all", hop: int = 64, operating_point: bool = True
             ) -> tuple[dict, WindowSet, np.ndarray]:
    dataset = Dataset(data)
    windows = build_windows(dataset, model.window, hop, model.fusion, context=model.context)
    if split != "all":
        windows = windows.of_split(split)
    if not len(windows):
        raise DatasetError(f"{data}: no windows in split {split!r}")
    predicted = predict(model, windows, operating_point=operating_point)
    summary = summarize(windows.label, predicted)
    summary["operating_point"] = model.meta.get("operating_point", {}).get("alpha") if operating_point else None
    names = dataset.header.get("joint_names", [])
    faults = windows.label != HEALTHY.index
    summary["fault_recall_by_joint"] = {
        (names[j] if j < len(names) else str(j)): round(float((predicted[sel] == windows.label[sel]).mean()), 6)
        for j in sorted(set(windows.joint.tolist())) if (sel := faults & (windows.joint == j)).any()}
    summary["dataset"] = {"path": str(data), "protocol": dataset.protocol, "seed": dataset.seed,
                          "episodes": len(dataset), "split": split, "hop": hop}
    summary["model"] = {"path": str(model.path), "model_id": model.model_id}
    return summary, windows, predicted


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped model)")
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--split", choices=["all", *SPLIT_CODES], default="all")
    parser.add_argument("--hop", type=int, default=64)
    parser.add_argument("--out", type=Path, default=None, help="directory for metrics.json, confusion.{md,png}")
    parser.add_argument("--raw", action="store_true", help="the network's own softmax, without the operating point")
    args = parser.parse_args(argv)
    try:
        model = load_model(args.model)
        summary, _, _ = evaluate(model, args.data, args.split, args.hop, operating_point=not args.raw)
    except (ModelLoadError, DatasetError) as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    print(per_class_table(summary))
    print()
    print(confusion_table(summary))
    print("\nfault recall by joint:", json.dumps(summary["fault_recall_by_joint"]))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
        (args.out / "confusion.md").write_text(per_class_table(summary) + "\n\n" + confusion_table(summary) + "\n")
        plot_confusion(summary, args.out / "confusion.png",
                       f"{model.model_id} on {args.data.name} ({summary['dataset']['protocol']}, {args.split})")
        print(f"wrote {args.out}/metrics.json, confusion.md, confusion.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
