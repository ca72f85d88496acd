"""One training run of the comparison: fit, test predictions, figures, all cached.

A run lives in <cache>/<protocol>/<name>/: result.json (what was run, on what, how long, the
figures), test_predictions.npz (per test window: probabilities, truth, training label, hidden
modes, joint, episode: every table is recomputed from it without retraining) and model.pkl
(the fitted classifier, our own pickle). result.json records the run's key (data, input,
windows, training config); a cached run whose key differs is trained again, so a changed
dataset or recipe never reuses stale figures. Delete a run's directory to redo it.
"""

from __future__ import annotations

import json
import pickle
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from fault_monitor.classifiers import METHODS
from fault_monitor.classifiers.base import WindowClassifier
from fault_monitor.classifiers.svm import SVMMethod
from fault_monitor.comparison.scores import prediction_figures
from fault_monitor.comparison.settings import (NEW_INPUT, PROTOCOL_HOP, QUICK_TEST_WINDOWS, THREADS, Settings,
                                               command_line, load_average, machine, utc_now)
from fault_monitor.comparison.store import WindowStore, digest
from fault_monitor.observability import HIDDEN_MODES
from fault_monitor.train import DEFAULT_WINDOW
from fault_monitor.windows import WindowSet


def run_name(method: str, variant: str, window: int, seed: int, tag: str = "", recipe_tag: str = "") -> str:
    """Return the run's cache directory name; `recipe_tag` (Settings.run_tag) tags the DCNN's only."""
    tags = [t for t in (tag, recipe_tag if method == "DCNN" else "") if t]
    return f"{method.lower().replace('-', '')}_{variant}_N{window}_s{seed}" + "".join(f"_{t}" for t in tags)


@dataclass
class Run:
    """A cached training run: its result, and lazily its classifier and test predictions."""

    directory: Path
    result: dict

    @property
    def ok(self) -> bool:
        return self.result.get("status") == "ok"

    @property
    def figures(self) -> dict | None:
        return self.result.get("test")

    def classifier(self) -> WindowClassifier:
        with open(self.directory / "model.pkl", "rb") as f:
            return pickle.load(f)  # our own cache, written by train_run

    def predictions(self) -> dict[str, np.ndarray]:
        with np.load(self.directory / "test_predictions.npz") as z:
            out = {k: z[k] for k in z.files}
        hidden = out.get("hidden")
        if hidden is not None and hidden.shape[1] < len(HIDDEN_MODES):   # cached before a mode existed: not hidden
            out["hidden"] = np.pad(hidden, ((0, 0), (0, len(HIDDEN_MODES) - hidden.shape[1])))
        return out


def load_run(settings: Settings, protocol: str, name: str) -> Run | None:
    path = settings.cache / protocol / name / "result.json"
    return Run(path.parent, json.loads(path.read_text())) if path.is_file() else None


def make_method(method: str, settings: Settings, **overrides) -> WindowClassifier:
    if method == "SVM":
        return SVMMethod(max_per_class=100, val_per_class=50, c_grid=(10.0,)) if settings.quick else SVMMethod()
    return METHODS[method](settings.train_config(method, **overrides))


def test_windows(windows: WindowSet, quick: bool) -> WindowSet:
    test = windows.of_split("test")
    if quick and len(test) > QUICK_TEST_WINDOWS:  # smoke run: a random sample of the test windows
        test = test.subset(np.sort(np.random.default_rng(0).choice(len(test), QUICK_TEST_WINDOWS, replace=False)))
    return test


def run_key(settings: Settings, store: WindowStore, protocol: str, method: str, variant: str, window: int,
            seed: int, overrides: dict) -> dict:
    config = None if method == "SVM" else settings.train_config(method, **overrides).to_dict()
    return {"windows": digest(store.key(protocol, window, variant)), "method": method, "variant": variant,
            "context": store.spec(protocol, variant).context, "seed": seed, "config": config,
            "quick": settings.quick}


def find_run(settings: Settings, store: WindowStore, protocol: str, method: str, variant: str = NEW_INPUT,
             window: int = DEFAULT_WINDOW, seed: int = 0, tag: str = "", **overrides) -> Run | None:
    """Return the cached run of these settings, if one with the same key exists (nothing is trained)."""
    run = load_run(settings, protocol, run_name(method, variant, window, seed, tag, settings.run_tag))
    key = run_key(settings, store, protocol, method, variant, window, seed, overrides)
    return run if run is not None and run.result.get("key") == key else None


def train_run(settings: Settings, store: WindowStore, protocol: str, method: str, variant: str = NEW_INPUT,
              window: int = DEFAULT_WINDOW, seed: int = 0, tag: str = "", **overrides) -> Run:
    """Train, evaluate and time one classifier, or return the cached run with the same key."""
    cached = find_run(settings, store, protocol, method, variant, window, seed, tag, **overrides)
    if cached is not None:
        return cached
    directory = settings.cache / protocol / run_name(method, variant, window, seed, tag, settings.run_tag)
    key = run_key(settings, store, protocol, method, variant, window, seed, overrides)
    ws = store.get(protocol, window, variant)
    train, val, test = ws.of_split("train"), ws.of_split("val"), test_windows(ws, settings.quick)
    classifier = make_method(method, settings, **overrides)
    print(f"  training {protocol}/{directory.name} ({len(train)} training windows, load {load_average()}) ...",
          flush=True)
    result = {"key": key, "protocol": protocol, "method": method, "variant": variant, "window": window, "seed": seed,
              "tag": tag, "hop": PROTOCOL_HOP[protocol], "quick": settings.quick, "input": ws.spec.to_dict(),
              "windows": {"train": len(train), "val": len(val), "test": len(test)},
              "split": ws.info.get("split"), "dataset": ws.info.get("dataset"), "config": key["config"],
              "command": command_line(), "date": utc_now(), "machine": machine(), "load_average_start": load_average()}
    directory.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    try:
        with threadpool_limits(THREADS):
            info = classifier.fit(train, val, seed)
    except FloatingPointError as exc:  # training.fit refuses a non-finite loss
        result |= {"status": "diverged", "error": str(exc), "train_s": time.perf_counter() - started}
        (directory / "result.json").write_text(json.dumps(result, indent=1) + "\n")
        print(f"  {directory.name}: diverged ({exc})", flush=True)
        return Run(directory, result)
    result |= {"status": "ok", "train_s": info["seconds"], "fit": info}
    result |= evaluate_run(classifier, test, store.evaluation_hidden(protocol, test), directory)
    result["load_average_end"] = load_average()
    with open(directory / "model.pkl", "wb") as f:
        pickle.dump(classifier, f)
    (directory / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    t = result["test"]
    print(f"  {directory.name}: balanced {t['balanced_accuracy']:.4f}, observable balanced "
          f"{t['observable_balanced_accuracy']:.4f}, trained in {result['train_s']:.0f} s", flush=True)
    return Run(directory, result)


def evaluate_run(classifier: WindowClassifier, test: WindowSet, hidden: np.ndarray, directory: Path) -> dict:
    """Test predictions (saved), figures and inference timing of a fitted classifier."""
    with threadpool_limits(THREADS):
        torch.set_num_threads(THREADS)
        started = time.perf_counter()
        probabilities = classifier.predict_windows(test)
        inference_s = time.perf_counter() - started
        timing = inference_timing(classifier, test)
    predictions = {"probabilities": probabilities, "truth": test.truth, "label": test.label, "hidden": hidden,
                   "joint": test.joint, "episode": test.episode, "start": test.start}
    np.savez_compressed(directory / "test_predictions.npz", **predictions)
    return {"test": prediction_figures(predictions), "test_inference_s": inference_s, "timing": timing}


def inference_timing(classifier: WindowClassifier, test: WindowSet, repeats: int = 30) -> dict:
    """Time the classifier on 1 thread, windows already materialised.

    The monitor's batch of 6 windows (one per joint and hop), and per window in batches of 512.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rng = np.random.default_rng(0)
        six = test.batch(np.sort(rng.choice(len(test), min(6, len(test)), replace=False)))
        large = test.batch(np.sort(rng.choice(len(test), min(512, len(test)), replace=False)))
        times = _timed(lambda: classifier.predict_proba(six), repeats, warm_up=3)
        large_times = _timed(lambda: classifier.predict_proba(large), 3, warm_up=1)
    finally:
        torch.set_num_threads(previous)
    return {"batch6_ms": 1000 * float(np.median(times)), "batch6_p90_ms": 1000 * float(np.percentile(times, 90)),
            "large_batch": int(large.shape[0]),
            "per_window_large_us": 1e6 * float(np.median(large_times)) / large.shape[0]}


def _timed(call, repeats: int, warm_up: int) -> list[float]:
    for _ in range(warm_up):
        call()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    return times
