"""Training time of the shipped model (target: <= 10 minutes on 2 CPU cores).

Times, on data/generalization (make model generates it), the stages of `make model` with
the shipped run's settings (models/dcnn.json `training`): building the windows, the
normalisation statistics, two epochs of `training.fit` (every epoch is the same work:
max_per_class windows per class plus a fixed validation sample), and scoring the test and
validation splits (model card, operating point). The projection for the shipped run is
build + statistics + epochs_run x seconds per epoch + scoring, printed next to what the
shipped run itself took (on a shared, loaded machine).

    .venv/bin/python bench/bench_train.py [--data data/generalization] [--epochs 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch

from common import REPO, print_table, write_results

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.dataset import Dataset
from fault_monitor.labels import NUM_CLASSES
from fault_monitor.model_input import spec_from_metadata
from fault_monitor.observability import ObservabilityConfig
from fault_monitor.training import TrainConfig, fit, predict_logits, untrained_network
from fault_monitor.windows import build_windows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=REPO / "data/generalization")
    parser.add_argument("--epochs", type=int, default=2)
    args = parser.parse_args()
    if not (args.data / "dataset.json").is_file():
        print(f"bench_train: {args.data} has no dataset (make model generates data/generalization)", file=sys.stderr)
        return 2
    shipped = json.loads((REPO / "models/dcnn.json").read_text())
    trained = shipped["training"]
    config = TrainConfig(**{k: trained[k] for k in asdict(TrainConfig()) if k in trained})
    config = replace(config, epochs=args.epochs, patience=args.epochs + 1, progress=False)

    started = time.perf_counter()
    spec = spec_from_metadata(shipped)
    observability = ObservabilityConfig.from_dict(shipped["observability"]) if shipped.get("observability") \
        else ObservabilityConfig()
    windows = build_windows(Dataset(args.data), shipped["window"], shipped["hop_train"], spec, split_seed=config.seed,
                            command_dropout=shipped["dataset"].get("command_dropout", 0.0),
                            observability=observability)
    train, val, test = windows.of_split("train"), windows.of_split("val"), windows.of_split("test")
    build_s = time.perf_counter() - started

    started = time.perf_counter()
    model = untrained_network(lambda: DCNN(shipped["window"], train.channels, NUM_CLASSES), train, config.seed)
    stats_s = time.perf_counter() - started

    history = fit(model, train, val, config)
    epoch_s = history.seconds / len(history.epochs)

    torch.set_num_threads(config.threads)
    started = time.perf_counter()
    predict_logits(model, test)
    predict_logits(model, val)
    score_s = time.perf_counter() - started

    projected = build_s + stats_s + trained["epochs_run"] * epoch_s + score_s
    rows = [
        {"figure": "build windows (residual front end over every episode, train/val/test)", "value": f"{build_s:.0f}",
         "unit": "s"},
        {"figure": "normalisation statistics", "value": f"{stats_s:.1f}", "unit": "s"},
        {"figure": f"one epoch ({config.max_per_class} per class, {config.threads} threads; mean of {args.epochs})",
         "value": f"{epoch_s:.0f}", "unit": "s"},
        {"figure": f"scoring test + validation splits ({len(test) + len(val)} windows)", "value": f"{score_s:.0f}",
         "unit": "s"},
        {"figure": f"projected shipped run ({trained['epochs_run']} epochs)", "value": f"{projected / 60:.1f}",
         "unit": "min (goal <= 10)"},
        {"figure": "the shipped run as it happened (shared, loaded machine)", "value": f"{trained['seconds'] / 60:.1f}",
         "unit": "min (fit only)"},
    ]
    print_table(rows)
    write_results("bench_train", rows, {"data": str(args.data), "epochs_measured": args.epochs,
                                        "config": config.to_dict(), "model": shipped["model_id"]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
