"""Why observable sensor offsets (F2) are missed: the offset trace against what healthy joints show.

    .venv/bin/python bench/offset_evidence.py                 # input (e) shipped and (d), seed 0
    .venv/bin/python bench/offset_evidence.py --variants e    # one input

Reads the comparison's cached generalization runs (bench/compare_methods.py: the DCNN at
N1 = 512, seed 0; nothing is trained) and their test windows, and prints:
1. observable F2 and F8 test windows by the offset's size in standard errors of the
   estimator (|f_b| / offset_std, the margin observability.py compares with z = 3), and the
   DCNN's recall in each band;
2. what a HEALTHY joint's window-mean |offset z-score| reaches (median, 99th percentile),
   in healthy episodes and beside a faulty joint (the episode's fault class, on another
   joint), and how often the DCNN calls that healthy joint F2.
An offset is told apart only where its trace stands out of what healthy joints show in the
same situations. Writes results/offset_evidence.md and .csv.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fault_monitor.comparison.runs import find_run
from fault_monitor.comparison.settings import INPUTS, Settings, default_settings, load_average
from fault_monitor.comparison.store import WindowStore
from fault_monitor.comparison.tables import header, write_csv, write_markdown
from fault_monitor.labels import CODES, HEALTHY, LABELS
from fault_monitor.observability import SIGNAL
from fault_monitor.train import DEFAULT_WINDOW

REPO = Path(__file__).resolve().parent.parent
BANDS = ((0.0, 3.0), (3.0, 10.0), (10.0, 20.0), (20.0, 50.0), (50.0, np.inf))
OFFSET_CLASSES = ("F2", "F8")
CHUNK = 4000


def window_rows(windows, predictions: dict) -> np.ndarray:
    """Row of `windows` for each test prediction (by episode, joint and start)."""
    keys = zip(windows.episode.tolist(), windows.joint.tolist(), windows.start.tolist())
    index = {key: i for i, key in enumerate(keys)}
    keys = zip(predictions["episode"].tolist(), predictions["joint"].tolist(), predictions["start"].tolist())
    return np.array([index[key] for key in keys])


def offset_signals(windows, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Window means of |offset z| and of offset_std, the target joint's own channels."""
    z, std = [], []
    for lo in range(0, len(rows), CHUNK):
        signals = windows.joint_signals(rows[lo:lo + CHUNK])
        z.append(np.abs(signals[:, SIGNAL["offset_z"]].mean(axis=-1)))
        std.append(signals[:, SIGNAL["offset_std"]].mean(axis=-1))
    return np.concatenate(z), np.concatenate(std)


def band_text(lo: float, hi: float) -> str:
    return f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"≥ {lo:g}"


def evidence(variant: str, store: WindowStore, settings: Settings,
             protocol: str = "generalization") -> tuple[list[dict], list[dict]]:
    """Return the two tables' rows (offset bands, healthy windows by the episode's fault) of one input."""
    run = find_run(settings, store, protocol, "DCNN", variant, DEFAULT_WINDOW, 0)
    if run is None:
        raise SystemExit(f"no cached {protocol} run of DCNN ({variant}) at N1 = {DEFAULT_WINDOW}, seed 0: "
                         f"run `bench/compare_methods.py --stage variants --generalization-data "
                         f"{settings.generalization_data}` first")
    windows = store.get(protocol, DEFAULT_WINDOW, variant)
    predictions = run.predictions()
    rows = window_rows(windows, predictions)
    z, std = offset_signals(windows, rows)
    said = predictions["probabilities"].argmax(axis=1)
    truth, label = predictions["truth"], predictions["label"]
    size = windows.sizes[rows, 0]
    margin = np.where(std > 0, size / np.maximum(std, 1e-12), 0.0)
    bands = []
    for code in OFFSET_CLASSES:
        cls = CODES.index(code)
        observable = (truth == cls) & (label == cls)   # the canonical target is the truth: no twin
        for lo, hi in BANDS:
            pick = observable & (margin >= lo) & (margin < hi)
            if pick.any():
                bands.append({"input": variant, "class": code, "margin": band_text(lo, hi), "windows": int(pick.sum()),
                              "recall": float((said[pick] == cls).mean()),
                              "median_abs_offset_z": float(np.median(z[pick]))})
    dataset = store.dataset(protocol)
    fault_of = {r.episode_id: (r.spec["label"], int(r.spec["fault_joint"])) for r in dataset.records}
    beside = np.array([fault_of[int(e)][0] for e in predictions["episode"]])
    pairs = zip(predictions["episode"].tolist(), predictions["joint"].tolist())
    other_joint = np.array([fault_of[e][1] != j for e, j in pairs])
    healthy = truth == HEALTHY.index
    f2 = CODES.index("F2")
    neighbours = []
    for code in CODES:
        pick = healthy & (beside == code) & other_joint   # not the faulty joint itself (before its onset)
        if pick.any():
            neighbours.append({"input": variant, "episode_fault": code, "healthy_windows": int(pick.sum()),
                               "abs_offset_z_p50": float(np.quantile(z[pick], 0.5)),
                               "abs_offset_z_p99": float(np.quantile(z[pick], 0.99)),
                               "called_F2": float((said[pick] == f2).mean())})
    return bands, neighbours


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="offset_evidence", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", choices=[k for k, v in INPUTS.items() if v.kind == "residual"],
                        default=["e", "d"])
    parser.add_argument("--generalization-data", type=Path, default=REPO / "data/generalization_300")
    args = parser.parse_args(argv)
    settings = default_settings(REPO, generalization_data=args.generalization_data)
    store = WindowStore(settings)
    if not store.available("generalization"):
        raise SystemExit(f"{args.generalization_data}: no complete generalization dataset (see `make compare`)")
    started, load = time.perf_counter(), load_average()
    bands, neighbours = [], []
    for variant in args.variants:
        b, n = evidence(variant, store, settings)
        bands += b
        neighbours += n
    names = {label.code: label.name for label in LABELS}
    lines = ["| input | class | size / offset_std | windows | recall % | median window-mean abs(offset z) |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['input']} | {r['class']} | {r['margin']} | {r['windows']} | {100 * r['recall']:.1f} | "
              f"{r['median_abs_offset_z']:.1f} |" for r in bands]
    lines += ["", "| input | healthy joint, the episode's fault on another joint | windows | abs(offset z) median | "
              "99th percentile | called F2 % |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['input']} | {r['episode_fault']} {names[r['episode_fault']]} | {r['healthy_windows']} | "
              f"{r['abs_offset_z_p50']:.1f} | {r['abs_offset_z_p99']:.1f} | {100 * r['called_F2']:.2f} |"
              for r in neighbours]
    print("\n".join(lines))
    notes = [f"Test split of {args.generalization_data} (episodes never trained on), DCNN N1 = {DEFAULT_WINDOW}, "
             "seed 0, raw softmax (the comparison's cached runs). Observable: the window's training target is "
             "its truth (observability.py finds no twin). abs(offset z): window mean of the target joint's "
             "offset estimate over its standard error (sensor_estimator.py); observability.py calls an offset "
             "visible at 3 (or the joint's healthy floor, if higher)."]
    md = header("Sensor offsets against what healthy joints show", settings, load, time.perf_counter() - started,
                notes)
    write_markdown(settings.results / "offset_evidence.md", md + lines)
    write_csv(settings.results / "offset_evidence.csv", [{"table": "bands", **r} for r in bands] +
              [{"table": "healthy", **r} for r in neighbours])
    return 0


if __name__ == "__main__":
    sys.exit(main())
