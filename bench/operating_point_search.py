"""Class-wise operating points scored on one dataset's windows: the network runs once, the prior moves.

    .venv/bin/python bench/operating_point_search.py --data data/validation --vary F8=0.25,0.5,0.75 F9=0.25,0.5,0.75
    .venv/bin/python bench/operating_point_search.py --data data/validation --settle 0,1,2,3,4,6

Every combination of the --vary powers (the classes not named keep the model's own power) is
scored exactly as `evaluate --split all --hop 64` scores the model at that point: the same
windows (fault_monitor.evaluate's WindowSet), the same metrics (observable balanced, balanced,
set accuracy, healthy windows called a fault on a healthy arm and beside a fault) and the
observable recall of every class. The network's logits are computed once; each point only
adds its log prior (model_io.log_prior_of), so a grid of nine points costs one evaluation.
Each row also gives the figures as the monitor counts each window (observability.window_label,
`evaluate`'s "as the monitor counts" line), which is what `--settle` moves: the seconds the
offset rule-out waits after the sensor fit forgot its past (`offset_rule_out_settle_s`; the
windows' hidden modes are recomputed for each value). Choose on validation episodes, confirm
online (`tools/set_operating_point.py` or `tools/set_rule_out_settle.py` on a copy, then
bench_monitor.py --model <copy>), and score the unseen episodes only with the chosen point.
Writes results/operating_point_search[_<tag>].csv/.json.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from common import REPO, add_tag_argument, print_table, tagged, write_results

from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.labels import CODES, MAX_ALPHA, get_label
from fault_monitor.metrics import healthy_claims, observability_summary, summarize
from fault_monitor.model_io import (LoadedModel, class_powers, describe_operating_point, load_model_or_refuse,
                                    log_prior_of, probabilities)
from fault_monitor.observability import window_labels
from fault_monitor.windows import WindowSet, assign_visibility, build_windows


def parse_vary(items: list[str]) -> dict[int, list[float]]:
    """['F8=0.25,0.5'] -> {7: [0.25, 0.5]}; a bad item is refused by name (ValueError)."""
    grid: dict[int, list[float]] = {}
    for item in items:
        code, _, values = item.partition("=")
        try:
            index = get_label(code).index
            powers = [float(v) for v in values.split(",")]
        except (KeyError, ValueError):
            raise ValueError(f"--vary {item!r}: expected CODE=P1,P2,..., e.g. F8=0.25,0.5") from None
        if index in grid:
            raise ValueError(f"--vary names {code} twice")
        if not all(np.isfinite(p) and 0.0 <= p <= MAX_ALPHA for p in powers):
            raise ValueError(f"--vary {item!r}: powers must lie in [0, {MAX_ALPHA:g}]")
        grid[index] = powers
    return grid


def parse_settle(text: str) -> list[float]:
    """'0,1.5,3' -> [0.0, 1.5, 3.0]; anything but finite seconds >= 0 is refused by name (ValueError)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--settle {text!r}: expected S1,S2,... seconds, e.g. 0,2,3") from None
    if not all(math.isfinite(v) and v >= 0 for v in values):
        raise ValueError(f"--settle {text!r}: seconds must be finite and >= 0")
    return values


def network_logits(model: LoadedModel, windows: WindowSet, batch: int = 512) -> np.ndarray:
    """(N, 10) the network's logits for every window (no operating point)."""
    out = []
    for s in range(0, len(windows), batch):
        out.append(model.logits(windows.batch(np.arange(s, min(s + batch, len(windows))))))
    return np.concatenate(out).astype(np.float64)


def points(base: dict, grid: dict[int, list[float]]) -> list[dict]:
    """Every combination of the grid's powers over the model's own class-wise point."""
    indices = sorted(grid)
    out = []
    for combo in itertools.product(*(grid[i] for i in indices)):
        powers = class_powers(base).copy()
        powers[indices] = combo
        out.append({**base, "class_alpha": powers.tolist()})
    return out


def lowest(recall: dict) -> str:
    worst = min((c for c in CODES if recall[c] is not None), key=lambda c: recall[c])
    return f"{worst} {100 * recall[worst]:.1f}"


def score(windows: WindowSet, logits: np.ndarray, point: dict, where: Path, settle: float) -> dict:
    """One row: the point's figures on these windows, as `evaluate` computes them (hidden modes at `settle`)."""
    predicted = probabilities(logits, log_prior_of(point, where)).argmax(1)
    plain = summarize(windows.truth, predicted)
    seen = observability_summary(windows.truth, predicted, windows.hidden)
    counted = observability_summary(windows.truth, window_labels(predicted, windows.hidden), windows.hidden)
    claims = healthy_claims(windows.truth, predicted, windows.episode, windows.start)
    recall = seen["observable_per_class_recall"]
    row = {"point": describe_operating_point(point), "rule_out_settle_s": settle,
           "observable_balanced_%": round(100 * seen["observable_balanced_accuracy"], 2),
           "balanced_%": round(100 * plain["balanced_accuracy"], 2),
           "set_accuracy_%": round(100 * seen["set_accuracy"], 2),
           "mean_set_size": round(seen["mean_set_size"], 3),
           "lowest_class": lowest(recall),
           "healthy_arm_claims": claims["healthy_arm"]["called_a_fault"],
           "beside_fault_claims": claims["beside_a_fault"]["called_a_fault"],
           "counted_observable_balanced_%": round(100 * counted["observable_balanced_accuracy"], 3),
           "counted_set_accuracy_%": round(100 * counted["set_accuracy"], 2),
           "counted_lowest_class": lowest(counted["observable_per_class_recall"])}
    return row | {f"{c}_%": ("–" if recall[c] is None else round(100 * recall[c], 1)) for c in CODES} | {
        f"counted_{c}_%": ("–" if r is None else round(100 * r, 1))
        for c, r in counted["observable_per_class_recall"].items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped one)")
    parser.add_argument("--data", type=Path, default=REPO / "data/validation", help="dataset directory")
    parser.add_argument("--vary", nargs="+", default=[], metavar="CODE=P1,P2,...",
                        help="the powers to try for a class (every combination of the classes named)")
    parser.add_argument("--settle", default=None, metavar="S1,S2,...",
                        help="the offset rule-out's waits to try, seconds (default: the model's own)")
    parser.add_argument("--hop", type=int, default=64)
    add_tag_argument(parser)
    args = parser.parse_args(argv)
    if args.hop < 1:
        parser.error("--hop must be >= 1")
    if not args.vary and args.settle is None:
        parser.error("give --vary, --settle or both")
    try:
        grid = parse_vary(args.vary)
        settles = None if args.settle is None else parse_settle(args.settle)
    except ValueError as exc:
        parser.error(str(exc))
    if not (args.data / "dataset.json").is_file():
        parser.error(f"--data {args.data}: no dataset.json (make it with `make validation` or generate_dataset)")
    model = load_model_or_refuse(parser, args.model)
    base = model.meta.get("operating_point")
    if not base or model.spec.kind != "residual":
        parser.error(f"--model {model.path}: needs a residual model with an operating point (class prior)")
    started = time.perf_counter()
    try:
        windows = build_windows(Dataset(args.data), model.window, args.hop, model.spec,
                                observability=model.observability)
    except DatasetError as exc:
        parser.error(f"--data: {exc}")
    if settles is not None and not model.observability.offset_rule_out:
        parser.error(f"--model {model.path}: has no offset rule-out (its sensor fit does not restart at an onset): "
                     "--settle has nothing to move")
    logits = network_logits(model, windows)
    rows = []
    for settle in settles or [model.observability.offset_rule_out_settle_s]:
        if settles is not None:
            assign_visibility(windows, replace(model.observability, offset_rule_out_settle_s=settle))
        rows += [score(windows, logits, point, model.path, settle) for point in points(base, grid)]
    print_table(rows)
    write_results(tagged("operating_point_search", args.tag), rows,
                  {"model": str(model.path), "model_id": model.model_id, "data": str(args.data), "hop": args.hop,
                   "windows": len(windows), "model_point": describe_operating_point(base),
                   "seconds": round(time.perf_counter() - started)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
