"""Each member alone and their ensemble, on the same windows, at one operating point.

    .venv/bin/python bench/bench_ensemble.py --members models/dcnn.pt data/exp/seed1.pt data/exp/seed2.pt \
        --data data/unseen data/validation

For every dataset the windows are built once (the members must read the same ones:
tools/ensemble_models.py's check), and each member and the ensemble of all of them (the mean
of their log-probabilities, classifiers/ensemble.py, as its file would load) are predicted by
evaluate's `predict` and scored as `evaluate --split all --hop 64` scores a model: observable balanced, balanced, set
accuracy and set size, observable recall per class, healthy windows called healthy. Every row
uses the FIRST member's operating point (the shipped class-wise one for models/dcnn.pt), so that
the rows differ by the networks alone; --raw scores the networks' own softmax instead. An
ensemble file made by tools/ensemble_models.py from the same members gives `evaluate` the
ensemble row's figures. Writes results/bench_ensemble[_TAG].csv/.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from common import print_table, write_results

from fault_monitor.classifiers.ensemble import Ensemble
from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.evaluate import predict
from fault_monitor.labels import CODES, HEALTHY
from fault_monitor.metrics import observability_summary, summarize
from fault_monitor.model_ensemble import ensemble_metadata
from fault_monitor.model_io import LoadedModel, ModelLoadError, describe_operating_point, load_model
from fault_monitor.windows import WindowSet, build_windows


def score_row(name: str, data: Path, predicted: np.ndarray, windows: WindowSet) -> dict:
    plain = summarize(windows.truth, predicted)
    seen = observability_summary(windows.truth, predicted, windows.hidden)
    recall = seen["observable_per_class_recall"]
    healthy = windows.truth == HEALTHY.index
    return {"dataset": data.name, "model": name,
            "observable balanced %": round(100 * seen["observable_balanced_accuracy"], 2),
            "balanced %": round(100 * plain["balanced_accuracy"], 2),
            "set accuracy %": round(100 * seen["set_accuracy"], 2), "mean set size": round(seen["mean_set_size"], 3),
            **{f"{code} obs. recall %": (round(100 * recall[code], 1) if recall.get(code) is not None else "")
               for code in CODES[:-1]},
            "healthy called healthy %": round(100 * float((predicted[healthy] == HEALTHY.index).mean()), 2)}


def dataset_rows(members: list[LoadedModel], data: Path, hop: int, raw: bool) -> list[dict]:
    """Each member at the first member's operating point, then their ensemble, by `evaluate`'s own predict."""
    first = members[0]
    windows = build_windows(Dataset(data), first.window, hop, first.spec, observability=first.observability)
    if not len(windows):
        raise DatasetError(f"{data}: no windows")
    # The ensemble as loading its file would give it (classifiers/ensemble.py, model_ensemble.py); its
    # forward pass runs the members again, which costs a second pass but keeps one route for the figures.
    ensemble = replace(first, module=Ensemble([m.module for m in members]), backend=None,
                       meta=ensemble_metadata(members, "bench_ensemble"))
    models = [(m.model_id, replace(m, log_prior=first.log_prior)) for m in members]
    models.append((f"ensemble of {len(members)}", ensemble))
    return [score_row(name, data, predict(model, windows, operating_point=not raw), windows)
            for name, model in models]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=Path, nargs="+", required=True, help="trained model files (.pt), 2 or more")
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="generated datasets")
    parser.add_argument("--hop", type=int, default=64)
    parser.add_argument("--raw", action="store_true", help="the networks' own softmax (no operating point)")
    parser.add_argument("--tag", default="", help="results/bench_ensemble_<tag>.*")
    args = parser.parse_args(argv)
    if len(args.members) < 2:
        parser.error("--members needs 2 or more model files")
    if args.hop < 1:
        parser.error("--hop must be >= 1")
    for data in args.data:
        if not (data / "dataset.json").is_file():
            parser.error(f"--data {data}: no dataset.json (generate_dataset --out {data})")
    started = time.monotonic()
    try:
        members = [load_model(p) for p in args.members]
        ensemble_metadata(members, "bench_ensemble")   # refuse misfit members before any window is built
        rows = [row for data in args.data for row in dataset_rows(members, data, args.hop, args.raw)]
    except (ModelLoadError, DatasetError) as exc:
        print(f"bench_ensemble: {exc}", file=sys.stderr)
        return 2
    print_table(rows)
    point = "raw network" if args.raw else describe_operating_point(members[0].meta.get("operating_point"))
    write_results("bench_ensemble" + (f"_{args.tag}" if args.tag else ""), rows,
                  {"members": [str(p) for p in args.members], "operating point": point, "hop": args.hop,
                   "seconds": round(time.monotonic() - started, 1)})
    print(f"operating point: {point}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
