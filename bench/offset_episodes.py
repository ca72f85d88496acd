"""Offsets episode by episode (F2; F6 and F8 with --classes): the estimator's trace, and what the DCNN says.

    .venv/bin/python bench/offset_episodes.py --data data/unseen                       # the shipped model
    .venv/bin/python bench/offset_episodes.py --data data/unseen --models models/dcnn.pt other.pt
    .venv/bin/python bench/offset_episodes.py --data data/unseen --alphas 0 0.75       # two operating points
    .venv/bin/python bench/offset_episodes.py --data data/unseen --classes F2 F6 F8    # every offset class

For every episode of the dataset whose truth is a sensor offset (or, with --classes, an actuator
or mixed offset: F6 and F8, whose sensor-side evidence is the same estimator's), scored exactly as `evaluate
--split all --hop 64` scores it (fault_monitor.evaluate, the model's operating point or each of
--alphas), one row per model and operating point: the faulted joint, the offset |f_b|, the
episode's fault windows and how many of them are observable (observability.py finds no twin),
the median over those windows of the window-mean |offset z| (the estimator's offset over its
standard error, the DCNN's own input channel), of the same fit's |gain z| (what of a pure
offset the fit credits to a gain) and of |f_b| / offset_std (what it would be without noise),
the recall on the observable windows, what all its fault windows were called, and both z
medians over the observable windows the network missed.
An offset is a classifier's miss, not the physics', where its trace stands far above what a
healthy joint shows (results/offset_evidence.md: a 99th percentile of 5.3 in healthy episodes)
and the windows are still called healthy. Writes results/offset_episodes.csv/.json.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common import REPO, add_tag_argument, print_table, tagged, write_results

from fault_monitor.dataset import Dataset
from fault_monitor.evaluate import evaluate, predict
from fault_monitor.labels import CODES, alpha_refusal
from fault_monitor.metrics import observable_windows
from fault_monitor.model_io import LoadedModel, ModelLoadError, default_model_path, describe_operating_point, load_model
from fault_monitor.observability import SIGNAL
from fault_monitor.windows import WindowSet

OFFSET = CODES.index("F2")
OFFSET_CLASSES = ("F2", "F6", "F8")   # sensor, actuator and mixed offset: --classes


def episode_rows(model_path: Path, data: Path, hop: int, alphas: Sequence[float | None] = (None,),
                 classes: Sequence[str] = ("F2",)) -> list[dict]:
    """One row per episode of each of `classes` in `data` and operating point (None: the model's own)."""
    model = load_model(model_path)
    _, windows, _ = evaluate(model, data, hop=hop)    # the windows once; each operating point re-predicts them
    names = list(Dataset(data).header.get("joint_names", [])) or [str(j) for j in range(6)]
    rows = []
    for alpha in alphas:
        if alpha is not None:
            model.set_alpha(alpha)
        predicted = predict(model, windows)
        rows += [row for code in classes for row in offset_rows(model, windows, predicted, names, code)]
    return rows


def offset_rows(model: LoadedModel, windows: WindowSet, predicted: np.ndarray, names: list[str],
                code: str = "F2") -> list[dict]:
    """One row per episode whose truth is `code`: its windows, the estimator's evidence and what they were called."""
    target = CODES.index(code)
    rows = []
    offsets = np.flatnonzero(windows.truth == target)
    for episode in sorted(set(windows.episode[offsets].tolist())):
        pick = offsets[windows.episode[offsets] == episode]
        signals = windows.joint_signals(pick)
        z = np.abs(signals[:, SIGNAL["offset_z"]].mean(axis=-1))
        gain_z = np.abs(signals[:, SIGNAL["gain_z"]].mean(axis=-1))   # the same joint fit's gain estimate
        std = signals[:, SIGNAL["offset_std"]].mean(axis=-1)
        size = windows.sizes[pick, 0]
        observable = observable_windows(windows.truth[pick], windows.hidden[pick])   # as evaluate counts them
        said = predicted[pick]
        calls = np.bincount(said, minlength=len(CODES))
        missed = observable & (said != target)
        rows.append({
            "model": model.model_id, "operating point": describe_operating_point(model.meta.get("operating_point")),
            "class": code,
            "episode": int(episode), "joint": names[int(windows.joint[pick[0]])],
            "offset deg": round(float(np.degrees(size[0])), 2), "windows": int(pick.size),
            "observable": int(observable.sum()),
            "median abs(offset z)": round(float(np.median(z[observable])), 1) if observable.any() else "",
            "median abs(gain z)": round(float(np.median(gain_z[observable])), 1) if observable.any() else "",
            "median size/std": round(float(np.median(size[observable] / std[observable])), 1)
            if observable.any() else "",
            "observable recall %": round(100.0 * float((said[observable] == target).mean()), 1)
            if observable.any() else "",
            "called": " ".join(f"{CODES[c]}:{n}" for c, n in enumerate(calls) if n),
            # what the estimator showed where the network missed: a gain credited beside the offset,
            # or a plain offset trace called something else
            "missed: median abs(offset z) / abs(gain z)":
                f"{np.median(z[missed]):.1f} / {np.median(gain_z[missed]):.1f}" if missed.any() else ""})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="offset_episodes", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=REPO / "data/unseen", help="dataset directory")
    parser.add_argument("--models", type=Path, nargs="+", default=[default_model_path()])
    parser.add_argument("--alphas", type=float, nargs="+", default=[None],
                        help="operating points to score at (default: each model's own)")
    parser.add_argument("--hop", type=int, default=64)
    parser.add_argument("--classes", nargs="+", choices=OFFSET_CLASSES, default=["F2"],
                        help="the offset classes whose episodes get a row (default F2)")
    add_tag_argument(parser)
    args = parser.parse_args(argv)
    if args.hop < 1:
        parser.error("--hop must be >= 1")
    refusals = [why for a in args.alphas if (why := alpha_refusal("--alphas", a))]
    if refusals:
        parser.error(refusals[0])
    if not (args.data / "dataset.json").is_file():
        parser.error(f"--data {args.data}: no dataset.json (make it with `make evaluate` or generate_dataset)")
    started = time.perf_counter()
    rows = []
    for path in args.models:
        try:
            rows += episode_rows(path, args.data, args.hop, args.alphas, args.classes)
        except ModelLoadError as exc:
            parser.error(f"--models: {exc}")
    if not rows:
        parser.error(f"--data {args.data}: no episode of {' '.join(args.classes)} in it")
    print_table(rows)
    write_results(tagged("offset_episodes", args.tag), rows,
                  {"data": str(args.data), "hop": args.hop, "seconds": round(time.perf_counter() - started)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
