"""`train`: train the DCNN on a generated dataset and write models/dcnn.pt + dcnn.json.

    train --data data/generalization --out models/dcnn.pt

Adam with a per-epoch exponential learning-rate decay, L2 regularisation, early stopping
on the validation split, fixed seeds, CPU only. The normalisation statistics come from
the training split alone and are stored with the model. The test split is scored once,
at the end, and the figures go into the metadata. Training curves: <out>_training.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.fusion import MODES, Fusion
from fault_monitor.labels import NUM_CLASSES
from fault_monitor.metrics import per_class_table, plot_curves, summarize
from fault_monitor.model_io import save_model
from fault_monitor.training import History, TrainConfig, fit, normalisation, predict_logits
from fault_monitor.version import code_version
from fault_monitor.windows import build_windows

DEFAULT_WINDOW = 1024
DEFAULT_HOP = 64


def train_dcnn(data: Path, out: Path, window: int = DEFAULT_WINDOW, hop: int = DEFAULT_HOP,
               mode: str = "two_channel", context: bool = True, config: TrainConfig = TrainConfig(),
               command: str = "") -> dict:
    """Train, score on the test split, save; returns the metadata written."""
    dataset = Dataset(data)
    fusion = Fusion(mode=mode)
    windows = build_windows(dataset, window, hop, fusion, split_seed=config.seed, context=context)
    train, val = windows.of_split("train"), windows.of_split("val")
    if not len(train) or not len(val):
        raise DatasetError(f"{data}: needs training and validation windows (have {len(train)} and {len(val)})")
    model = DCNN(window, train.channels, NUM_CLASSES)
    centre, scale = normalisation(train, seed=config.seed)
    model.set_normalisation(torch.from_numpy(centre), torch.from_numpy(scale))
    history = fit(model, train, val, config)
    return describe_and_save(model, dataset, windows, history, config, hop, mode, context, out, command)


def describe_and_save(model: DCNN, dataset: Dataset, windows, history: History, config: TrainConfig, hop: int,
                      mode: str, context: bool, out: Path, command: str) -> dict:
    """After training: the operating point, test-split metrics, the metadata, the files."""
    train, val, test = windows.of_split("train"), windows.of_split("val"), windows.of_split("test")
    operating_point = choose_operating_point(model, train, val)
    log_prior = operating_point["alpha"] * np.log(np.asarray(operating_point["class_prior"]))
    test_summary = None
    if len(test):
        test_logits = predict_logits(model, test) + log_prior
        test_summary = summarize(test.label, test_logits.argmax(1))
        test_summary["raw_network"] = summarize(test.label, (test_logits - log_prior).argmax(1))
    fusion = Fusion(mode=mode)
    window = model.window
    meta = {
        "architecture": "DCNN", "window": window, "channels": train.channels, "context": context, "hop_train": hop,
        "sample_rate_hz": 1000, "joint_names": dataset.header.get("joint_names", []), "fusion": fusion.to_dict(),
        "normalisation": {"centre": model.mean.tolist(), "scale": model.std.tolist(),
                          "kind": "median/MAD, then asinh", "computed_on": f"{min(len(train), 4000)} training windows"},
        "protocol": dataset.protocol,
        "dataset": {"path": str(dataset.root), "seed": dataset.seed, "episodes": len(dataset),
                    "code_version": dataset.header.get("code_version"),
                    "windows": {"train": len(train), "val": len(val), "test": len(test)},
                    "split": windows.info.get("split"), "min_label_fraction": windows.info.get("min_label_fraction")},
        "training": config.to_dict() | {"best_epoch": history.best_epoch, "stopped_early": history.stopped_early,
                                        "seconds": round(history.seconds, 1), "epochs_run": len(history.epochs)},
        "history": history.epochs,
        "operating_point": operating_point,
        "metrics": {"test": test_summary},
        "code_version": code_version(),
        "command": command,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    meta = save_model(model, out, meta)
    plot_curves(history.epochs, out.with_name(out.stem + "_training.png"),
                f"DCNN N1={window} {mode}{' + context' if context else ''} on {dataset.protocol} (seed {config.seed})")
    return meta


ALPHAS = (0.0, 0.25, 0.5, 0.75, 1.0)


def choose_operating_point(model: torch.nn.Module, train, val) -> dict:
    """Prior re-weighting for real operation, chosen on the validation split.

    Training epochs are class-balanced, real operation is mostly healthy: the class prior
    (frequencies of the training windows) to the power alpha is added to the logits.
    alpha is the one of ALPHAS with the best macro-F1 on the validation windows in their
    natural proportions (it weighs false alarms, through precision, against missed faults)."""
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="dataset directory (generate_dataset --out)")
    parser.add_argument("--out", type=Path, default=Path("models/dcnn.pt"))
    parser.add_argument("--window", type=int, default=DEFAULT_WINDOW, help="N1, a multiple of 256")
    parser.add_argument("--hop", type=int, default=DEFAULT_HOP, help="samples between training windows")
    parser.add_argument("--mode", choices=MODES, default="two_channel", help="Eq. 12 input variant")
    parser.add_argument("--context", action=argparse.BooleanOptionalAction, default=True,
                        help="classify each joint with every joint's signals in view (model_input.py)")
    defaults = TrainConfig()
    for name, value in defaults.to_dict().items():
        if name == "progress":
            continue
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(value), default=value)
    args = parser.parse_args(argv)
    if args.window < 256 or args.window % 256:
        parser.error(f"--window must be a positive multiple of 256, got {args.window}")
    config = TrainConfig(**{k: getattr(args, k) for k in defaults.to_dict() if k != "progress"})
    try:
        meta = train_dcnn(args.data, args.out, args.window, args.hop, args.mode, args.context, config,
                          command="train " + " ".join(sys.argv[1:] if argv is None else argv))
    except (DatasetError, FloatingPointError, ValueError) as exc:
        print(f"train: {exc}", file=sys.stderr)
        return 2
    test = meta["metrics"]["test"]
    print(f"wrote {args.out} ({meta['model_id']}) after {meta['training']['epochs_run']} epochs, "
          f"{meta['training']['seconds']:.0f} s")
    if test:
        print(per_class_table(test))
    return 0


if __name__ == "__main__":
    sys.exit(main())
