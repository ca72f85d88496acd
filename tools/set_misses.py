"""Print where a model's set-accuracy misses are: how long after the onset, and which joint and labels.

    .venv/bin/python tools/set_misses.py --data data/unseen

A miss is a window whose truth is a fault and lies outside the label's ambiguity set (the windows
`set accuracy` counts against). `evaluate`'s windows and labels, hop 64 unless told, in both of its
readings: the network's word and the labels as the monitor counts each window
(`observability.window_label`). A window's age is the time from its truth's onset to its last
sample; a window younger than its own length (N1 = 512 ms) holds samples from before the onset.
README "Targets: met and missed" quotes the shipped model's lines.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.evaluate import evaluate
from fault_monitor.labels import CODES, HEALTHY
from fault_monitor.model_io import load_model_or_refuse
from fault_monitor.observability import set_masks, window_labels
from fault_monitor.windows import WindowSet

AGE_EDGES_S = (0.0, 0.25, 0.5, 1.0, 2.0, 5.0, float("inf"))


def miss_lines(windows: WindowSet, predicted: np.ndarray, names: list[str], top: int = 10) -> list[str]:
    """Return the report's lines for `predicted` (class indices, one per window), both readings."""
    fault = windows.truth != HEALTHY.index
    age = windows.fault_age / 1000.0
    lines = []
    for reading, labels in (("the network's word", predicted), ("as the monitor counts", window_labels(
            predicted, windows.hidden))):
        covered = set_masks(labels, windows.hidden)[np.arange(len(labels)), windows.truth]
        miss = fault & ~covered
        lines.append(f"{reading}: {int(miss.sum())} misses of {int(fault.sum())} fault windows, set accuracy "
                     f"{100 * covered[fault].mean():.2f} %" if fault.any() else f"{reading}: no fault windows")
        for low, high in zip(AGE_EDGES_S[:-1], AGE_EDGES_S[1:]):
            band = fault & (age >= low) & (age < high)
            lines.append(f"  {low:4.2f}-{high:<4g} s after the onset: {int((miss & band).sum()):5d} misses of "
                         f"{int(band.sum()):5d} windows")
        kinds = collections.Counter(zip(windows.joint[miss].tolist(), windows.truth[miss].tolist(),
                                        labels[miss].tolist()))
        for (joint, truth, label), count in kinds.most_common(top):
            name = names[joint] if joint < len(names) else str(joint)
            lines.append(f"  {count:5d}  {CODES[truth]} on {name} said {CODES[label]}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped one)")
    parser.add_argument("--hop", type=int, default=64, help="samples between windows, as evaluate's")
    parser.add_argument("--top", type=int, default=10, help="joint and label pairs to list per reading")
    args = parser.parse_args(argv)
    if args.hop < 1 or args.top < 0:
        parser.error(f"--hop must be >= 1 and --top >= 0, got {args.hop} and {args.top}")
    model = load_model_or_refuse(parser, args.model)
    if model.spec.kind != "residual":
        parser.error(f"--model {model.path}: not a residual model: it has no ambiguity sets")
    try:
        _, windows, predicted = evaluate(model, args.data, hop=args.hop)
        names = list(Dataset(args.data).header.get("joint_names", []))
    except DatasetError as exc:
        parser.error(str(exc))
    print("\n".join(miss_lines(windows, predicted, names, args.top)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
