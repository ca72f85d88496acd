"""Issue 3: SVM / ANN / LeNet-5 / LSTM / DCNN on both protocols, the DCNN's seeds, input
variants, noise and the seed paper's optimiser settings.

    .venv/bin/python bench/compare_methods.py --stage all          # everything, resumable
    .venv/bin/python bench/compare_methods.py --stage paper        # one stage
    .venv/bin/python bench/compare_methods.py --stage all --quick  # smoke run, minutes

Stages (each writes results/<stage files>.csv and .md, and refreshes the combined
results/compare_methods.csv / .md from whatever runs exist):

  paper           every method on the paper protocol (60 conditions, windows split at random)
  generalization  every method on the generalization protocol (split by episode)
  seeds           the DCNN from 10 random initialisations (min / mean / max)
  variants        the DCNN's inputs: (a) fused, (b) two_channel, (c) two_channel + context
  noise           accuracy at SNR 30 / 20 / 10 dB of white Gaussian noise (test time)
  lr              Adam at lr 0.2, decay 0.99 (the seed's) next to the project's defaults
  timing          re-time the comparison's models side by side (methods take turns)

Every training run is cached in data/bench_cache/<protocol>/<run>/ (result.json and the
fitted classifier, model.pkl): a rerun skips finished runs, and runs shared by stages (the
DCNN with context, seed 0, is in the comparison, the variants, the seeds, the noise test
and bench/sweep_window.py) are trained once. Delete a run's directory to redo it.

Fixed choices (see README / the report of issue 3):
- Input: every method of the comparison sees variant (c), the shipped model's layout,
  N1 = 1024 (train.DEFAULT_WINDOW); the variants stage varies the DCNN's input alone.
- Same windows for every method: paper protocol hop 29, split 70/20/10 at random over
  windows with split seed 0 (the seed's protocol, leaky); generalization hop 64 for
  training and test, split by episode (the dataset's 70/15/15).
- Torch methods: fault_monitor.training.fit with TrainConfig's defaults except threads = 1
  (two OpenMP threads on this shared two-core machine spin-wait and run ~10x slower);
  the seed of each run is in the tables.
- Accuracy: overall, balanced (mean per-class recall: the generalization test split is
  ~90 % healthy windows, so overall accuracy mostly counts healthy windows) and recall per
  class, on the whole test split.
- Noise: added at test time to the fused classifier input (every signal channel, not the
  one-hot target channels), per window and channel with power mean(x^2) / 10^(SNR/10);
  on a class-balanced test sample (<= 1000 windows per class), the same noise for every
  method.
"""

from __future__ import annotations

import argparse
import csv
import json
import pickle
import platform
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from common import machine as cpu_description  # noqa: E402

from fault_monitor.classifiers import METHODS  # noqa: E402
from fault_monitor.classifiers.base import WindowClassifier  # noqa: E402
from fault_monitor.dataset import Dataset  # noqa: E402
from fault_monitor.fusion import Fusion  # noqa: E402
from fault_monitor.labels import CODES, NUM_CLASSES  # noqa: E402
from fault_monitor.metrics import summarize  # noqa: E402
from fault_monitor.train import DEFAULT_WINDOW  # noqa: E402
from fault_monitor.training import TrainConfig, balanced_epoch  # noqa: E402
from fault_monitor.windows import WindowSet, build_windows  # noqa: E402
from sim_joint.robot import JOINT_NAMES  # noqa: E402

# variant -> (fusion mode, context)
VARIANTS = {"a": ("fused", False), "b": ("two_channel", False), "c": ("two_channel", True)}
VARIANT_TEXT = {"a": "(a) fused, per joint (Eq. 12)", "b": "(b) two_channel, per joint",
                "c": "(c) two_channel + context"}
COMPARISON_VARIANT = "c"
PROTOCOL_HOP = {"paper": 29, "generalization": 64}
PROTOCOL_TEXT = {"paper": "paper protocol (random window split)", "generalization": "generalization (episode split)"}
PAPER_SPLIT_SEED = 0
SEEDS = tuple(range(10))
SNRS_DB = (None, 30.0, 20.0, 10.0)        # None: clean
NOISE_SEED = 1234
NOISE_PER_CLASS = 1000
SEED_PAPER_LR = {"lr": 0.2, "lr_decay": 0.99}
STAGES = ("paper", "generalization", "variants", "lr", "noise", "seeds", "timing")

CLEAN_THREADS = 1


@dataclass(frozen=True)
class Settings:
    """Where data, cache and results live, and how big the runs are."""

    paper_data: Path
    generalization_data: Path
    results: Path
    cache: Path
    quick: bool
    seed_protocols: tuple[str, ...]

    def data(self, protocol: str) -> Path:
        return self.paper_data if protocol == "paper" else self.generalization_data

    def train_config(self, **overrides) -> TrainConfig:
        base = TrainConfig(threads=CLEAN_THREADS, progress=False)
        if self.quick:  # smoke run: a couple of short epochs
            base = replace(base, epochs=2, patience=2, max_per_class=150)
        return replace(base, **overrides)


def command_line() -> str:
    exe = Path(sys.executable)
    try:
        exe = exe.relative_to(REPO)
    except ValueError:
        pass
    script = Path(sys.argv[0]).resolve()
    try:
        script = script.relative_to(REPO)
    except ValueError:
        pass
    return " ".join([str(exe), str(script), *sys.argv[1:]])


def machine() -> str:
    return f"{cpu_description()}, torch {torch.__version__}, Python {platform.python_version()}"


# -- windows -------------------------------------------------------------------------------
class WindowCache:
    """WindowSets by (protocol, N1, variant), kept in memory (at most two: ~300 MB each)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.sets: dict[tuple, WindowSet] = {}

    def get(self, protocol: str, window: int, variant: str) -> WindowSet:
        key = (protocol, window, variant)
        if key not in self.sets:
            while len(self.sets) >= 2:
                self.sets.pop(next(iter(self.sets)))
            self.sets[key] = load_windows(self.settings, protocol, window, variant)
        return self.sets[key]


def load_windows(settings: Settings, protocol: str, window: int, variant: str) -> WindowSet:
    path = settings.data(protocol)
    if not (path / "dataset.json").is_file():
        args = "--protocol paper" if protocol == "paper" else "--protocol generalization --episodes 800"
        raise SystemExit(f"{path}: no dataset; make it with `.venv/bin/generate_dataset {args} --seed 1 --out {path}`")
    dataset = Dataset(path)
    if dataset.protocol != protocol:
        raise SystemExit(f"{path}: a {dataset.protocol} dataset, expected {protocol}")
    episodes = None
    if settings.quick and protocol == "generalization":  # the first 100 episodes only
        episodes = [r.episode_id for r in dataset.records[:100]]
    mode, context = VARIANTS[variant]
    start = time.perf_counter()
    windows = build_windows(dataset, window, PROTOCOL_HOP[protocol], Fusion(mode=mode), split_seed=PAPER_SPLIT_SEED,
                            episodes=episodes, context=context)
    windows.info["dataset"] = {"path": str(path), "seed": dataset.seed, "episodes": len(dataset) if episodes is None
                               else len(episodes), "code_version": dataset.header.get("code_version")}
    print(f"  windows {protocol} N1={window} variant {variant}: {len(windows)} "
          f"(train {int((windows.split == 0).sum())}, val {int((windows.split == 1).sum())}, "
          f"test {int((windows.split == 2).sum())}) in {time.perf_counter() - start:.0f} s", flush=True)
    return windows


def test_windows(windows: WindowSet, quick: bool) -> WindowSet:
    test = windows.of_split("test")
    if quick and len(test) > 3000:  # smoke run: a random sample of the test windows
        test = test.subset(np.sort(np.random.default_rng(0).choice(len(test), 3000, replace=False)))
    return test


# -- one training run ------------------------------------------------------------------------
def run_name(method: str, variant: str, window: int, seed: int, tag: str = "") -> str:
    return f"{method.lower().replace('-', '')}_{variant}_N{window}_s{seed}" + (f"_{tag}" if tag else "")


def make_method(method: str, config: TrainConfig, quick: bool) -> WindowClassifier:
    if method == "SVM":
        return SVMMethod(max_per_class=100, val_per_class=50, c_grid=(10.0,)) if quick else SVMMethod()
    return METHODS[method](config)


@dataclass
class Run:
    """A cached training run: its figures (result) and the fitted classifier (lazily)."""

    directory: Path
    result: dict

    def classifier(self) -> WindowClassifier:
        with open(self.directory / "model.pkl", "rb") as f:
            return pickle.load(f)  # our own cache, written by train_run below


def train_run(settings: Settings, windows: WindowCache, protocol: str, method: str, variant: str = COMPARISON_VARIANT,
              window: int = DEFAULT_WINDOW, seed: int = 0, tag: str = "", **config_overrides) -> Run:
    """Train, evaluate and time one classifier, or return the cached run."""
    directory = settings.cache / protocol / run_name(method, variant, window, seed, tag)
    result_path = directory / "result.json"
    if result_path.is_file():
        return Run(directory, json.loads(result_path.read_text()))
    config = settings.train_config(**config_overrides)
    ws = windows.get(protocol, window, variant)
    train, val, test = ws.of_split("train"), ws.of_split("val"), test_windows(ws, settings.quick)
    classifier = make_method(method, config, settings.quick)
    print(f"  training {protocol}/{directory.name} ...", flush=True)
    result = {"protocol": protocol, "method": method, "variant": variant, "window": window, "seed": seed,
              "tag": tag, "hop": PROTOCOL_HOP[protocol], "quick": settings.quick,
              "windows": {"train": len(train), "val": len(val), "test": len(test)},
              "split": ws.info.get("split"), "dataset": ws.info.get("dataset"),
              "config": config.to_dict() if method != "SVM" else None,
              "command": command_line(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "machine": machine()}
    started = time.perf_counter()
    try:
        with threadpool_limits(CLEAN_THREADS):
            info = classifier.fit(train, val, seed)
    except FloatingPointError as exc:  # training.fit refuses a non-finite loss
        result |= {"status": "diverged", "error": str(exc), "train_s": time.perf_counter() - started}
        print(f"  {directory.name}: diverged ({exc})", flush=True)
        directory.mkdir(parents=True, exist_ok=True)
        result_path.write_text(json.dumps(result, indent=1) + "\n")
        return Run(directory, result)
    result |= {"status": "ok", "train_s": info["seconds"], "fit": info}
    with threadpool_limits(CLEAN_THREADS):
        started = time.perf_counter()
        probabilities = classifier.predict_windows(test)
        result["test_inference_s"] = time.perf_counter() - started
        result["timing"] = inference_timing(classifier, test)
    summary = summarize(test.label, probabilities.argmax(1))
    result["test"] = summary
    directory.mkdir(parents=True, exist_ok=True)
    save_predictions(directory, test, probabilities.argmax(1))
    result["train_accuracy_last_epoch"] = info["history"][-1]["train_acc"] if info.get("history") else None
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / "model.pkl", "wb") as f:
        pickle.dump(classifier, f)
    result_path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"  {directory.name}: accuracy {summary['accuracy']:.4f}, balanced {summary['balanced_accuracy']:.4f}, "
          f"trained in {result['train_s']:.0f} s", flush=True)
    return Run(directory, result)


def inference_timing(classifier: WindowClassifier, test: WindowSet, repeats: int = 30) -> dict:
    """Classifier time on 1 thread, windows already materialised: the monitor's batch of
    6 windows (one per joint and hop), and per window in batches of 512."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rng = np.random.default_rng(0)
        six = test.batch(np.sort(rng.choice(len(test), min(6, len(test)), replace=False)))
        large = test.batch(np.sort(rng.choice(len(test), min(512, len(test)), replace=False)))
        for _ in range(3):
            classifier.predict_proba(six)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            classifier.predict_proba(six)
            times.append(time.perf_counter() - t)
        classifier.predict_proba(large)
        large_times = []
        for _ in range(3):
            t = time.perf_counter()
            classifier.predict_proba(large)
            large_times.append(time.perf_counter() - t)
    finally:
        torch.set_num_threads(previous)
    return {"batch6_ms": 1000 * float(np.median(times)), "batch6_p90_ms": 1000 * float(np.percentile(times, 90)),
            "large_batch": int(large.shape[0]), "per_window_large_us": 1e6 * float(np.median(large_times)) / large.shape[0]}


def save_predictions(directory: Path, test: WindowSet, predicted: np.ndarray) -> None:
    """Per test window: truth, prediction, joint, episode (for tables by joint, without rerunning)."""
    np.savez_compressed(directory / "test_predictions.npz", label=test.label, predicted=predicted,
                        joint=test.joint, episode=test.episode)


def test_predictions(settings: Settings, windows: WindowCache, run: Run) -> dict[str, np.ndarray] | None:
    """The run's saved test predictions; recomputed from its model if an older run lacks them."""
    path = run.directory / "test_predictions.npz"
    if not path.is_file():
        if run.result["status"] != "ok":
            return None
        r = run.result
        test = test_windows(windows.get(r["protocol"], r["window"], r["variant"]), settings.quick)
        with threadpool_limits(CLEAN_THREADS):
            save_predictions(run.directory, test, run.classifier().predict_windows(test).argmax(1))
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def by_joint_tables(settings: Settings, windows: WindowCache, runs: list[Run]) -> list[str]:
    """Accuracy per target joint for every method, and the DCNN's recall per joint and class:
    where a fault is invisible (a sensor offset on a joint that carries no gravity load is
    compensated by the controller and leaves no trace), it shows up here."""
    names = [n.removesuffix("_joint") for n in JOINT_NAMES]
    lines = ["Accuracy % by target joint (test windows of that joint):", "",
             "| method | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    dcnn = None
    for run in runs:
        p = test_predictions(settings, windows, run)
        if p is None:
            continue
        if run.result["method"] == "DCNN":
            dcnn = p
        cells = [pct(float((p["predicted"][p["joint"] == j] == p["label"][p["joint"] == j]).mean()), 1)
                 if (p["joint"] == j).any() else "–" for j in range(len(names))]
        lines.append(f"| {run.result['method']} | " + " | ".join(cells) + " |")
    if dcnn is not None:
        lines += ["", "DCNN recall % by target joint and class:", "",
                  "| joint | " + " | ".join(CODES) + " |", "|---" * (len(CODES) + 1) + "|"]
        for j, name in enumerate(names):
            cells = []
            for c in range(NUM_CLASSES):
                sel = (dcnn["joint"] == j) & (dcnn["label"] == c)
                cells.append(pct(float((dcnn["predicted"][sel] == c).mean()), 0) if sel.any() else "–")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


# -- tables --------------------------------------------------------------------------------
def pct(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{100 * x:.{digits}f}"


def run_row(run: Run) -> dict:
    r = run.result
    row = {"protocol": r["protocol"], "method": r["method"], "variant": r["variant"], "N1": r["window"],
           "seed": r["seed"], "tag": r.get("tag", ""), "status": r["status"]}
    test = r.get("test") or {}
    per_class = test.get("per_class", {})
    fit = r.get("fit", {})
    timing = r.get("timing", {})
    row |= {"accuracy": test.get("accuracy"), "balanced_accuracy": test.get("balanced_accuracy")}
    row |= {f"recall_{c}": per_class.get(c, {}).get("recall") for c in CODES}
    row |= {"train_s": round(r.get("train_s", float("nan")), 1), "epochs_run": fit.get("epochs_run"),
            "best_epoch": fit.get("best_epoch"), "parameters": fit.get("parameters"),
            "infer_batch6_ms": _round(timing.get("batch6_ms"), 3),
            "infer_per_window_batch6_ms": _round(timing.get("batch6_ms") and timing["batch6_ms"] / 6, 3),
            "infer_per_window_large_us": _round(timing.get("per_window_large_us"), 1),
            "train_windows": r["windows"]["train"], "val_windows": r["windows"]["val"],
            "test_windows": r["windows"]["test"], "lr": (r.get("config") or {}).get("lr"),
            "lr_decay": (r.get("config") or {}).get("lr_decay"), "error": r.get("error", "")}
    return row


def _round(x: float | None, digits: int) -> float | None:
    return None if x is None else round(float(x), digits)


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def markdown_header(title: str, settings: Settings, stage_seconds: float | None, notes: list[str]) -> list[str]:
    lines = [f"# {title}", "", "Made by:", "", "```", command_line(), "```", "",
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {machine()}."]
    if stage_seconds is not None:
        lines[-1] += f" This invocation took {stage_seconds / 60:.1f} min (cached runs are not retrained)."
    if settings.quick:
        lines += ["", "**QUICK SMOKE RUN: 2 epochs, subsampled data. These numbers mean nothing.**"]
    lines += [""] + notes + [""]
    return lines


def write_markdown(path: Path, lines: list[str]) -> None:
    path.write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote {path}", flush=True)


def per_class_table(runs: list[Run], first_column: str) -> list[str]:
    lines = [f"| {first_column} | " + " | ".join(CODES) + " | balanced |", "|---" * (len(CODES) + 2) + "|"]
    for label, run in [(lab, r) for lab, r in runs]:
        test = run.result.get("test")
        if not test:
            lines.append(f"| {label} | " + " | ".join("–" for _ in CODES) + f" | {run.result['status']} |")
            continue
        recalls = [pct(test["per_class"][c]["recall"], 1) for c in CODES]
        lines.append(f"| {label} | " + " | ".join(recalls) + f" | {pct(test['balanced_accuracy'], 1)} |")
    return lines


# -- stages ---------------------------------------------------------------------------------
def stage_methods(settings: Settings, windows: WindowCache, protocol: str, started: float) -> list[Run]:
    """Every method on one protocol, variant (c), seed 0."""
    runs = [train_run(settings, windows, protocol, method) for method in METHODS]
    rows = [run_row(r) for r in runs]
    write_csv(settings.results / f"compare_{protocol}.csv", rows)
    lines = markdown_header(f"Methods on the {PROTOCOL_TEXT[protocol]}", settings, time.perf_counter() - started,
                            notes=split_notes(runs[0]))
    lines += ["| method | accuracy % | balanced % | train s | epochs | infer ms / batch of 6 | µs / window (batch 512) "
              "| parameters |", "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['method']} | {pct(row['accuracy'])} | {pct(row['balanced_accuracy'])} | {row['train_s']} | "
                     f"{row['epochs_run'] or '–'} | {row['infer_batch6_ms']} | {row['infer_per_window_large_us']} | "
                     f"{row['parameters'] or '–'} |")
    lines += ["", "Recall % per class (test split):", ""]
    lines += per_class_table([(r.result["method"], r) for r in runs], "method")
    lines += [""] + by_joint_tables(settings, windows, runs)
    write_markdown(settings.results / f"compare_{protocol}.md", lines)
    return runs


def split_notes(run: Run) -> list[str]:
    r = run.result
    w = r["windows"]
    ds = r.get("dataset") or {}
    return [f"Dataset {ds.get('path')} (seed {ds.get('seed')}, {ds.get('episodes')} episodes, code "
            f"{ds.get('code_version')}); N1 = {r['window']}, hop {r['hop']}, input {VARIANT_TEXT[r['variant']]}; "
            f"split: {r.get('split')}; windows train {w['train']}, val {w['val']}, test {w['test']}. "
            f"Training seed {r['seed']}; torch methods: TrainConfig {json.dumps(strip_config(r.get('config')))}."]


def strip_config(config: dict | None) -> dict:
    return {k: v for k, v in (config or {}).items() if k not in ("progress",)}


def combined_report(settings: Settings, windows: WindowCache, started: float) -> None:
    """results/compare_methods.{csv,md}: both protocols side by side, from the cached runs."""
    runs = {(p, m): load_run(settings, p, run_name(m, COMPARISON_VARIANT, DEFAULT_WINDOW, 0))
            for p in PROTOCOL_HOP for m in METHODS}
    available = [r for r in runs.values() if r is not None]
    if not available:
        return
    write_csv(settings.results / "compare_methods.csv", [run_row(r) for r in available])
    notes = ["Every method: input (c) two_channel + context (the shipped layout), N1 = "
             f"{DEFAULT_WINDOW}, training seed 0, the same windows for every method. Paper protocol: 60 "
             "fixed conditions, hop 29, windows split 70/20/10 at random (train and test windows overlap "
             "in time: the seed's protocol, it leaks). Generalization: 800 randomised episodes, hop 64, split "
             "by episode 70/15/15 (no test window overlaps a training episode). 'balanced' is the mean "
             "recall over the 10 classes; the generalization test split is mostly healthy windows, so "
             "its overall accuracy flatters every method too. Inference: 1 thread, windows already built.",
             "", "Per-protocol details: compare_paper.md, compare_generalization.md."]
    lines = markdown_header("Fault classifiers on both protocols (issue 3)", settings, None, notes)
    lines += ["| method | paper: accuracy % | paper: balanced % | generalization: accuracy % | "
              "generalization: balanced % | balanced drop (points) | train s paper / gen. | "
              "infer ms / batch of 6 | µs / window (batch 512) |", "|---|---|---|---|---|---|---|---|---|"]
    for m in METHODS:
        p, g = runs[("paper", m)], runs[("generalization", m)]
        pt, gt = (p.result.get("test") if p else None), (g.result.get("test") if g else None)
        drop = (f"{100 * (pt['balanced_accuracy'] - gt['balanced_accuracy']):.1f}" if pt and gt else "–")
        timing = (g or p).result.get("timing", {}) if (g or p) else {}
        lines.append(
            f"| {m} | {pct(pt and pt['accuracy'])} | {pct(pt and pt['balanced_accuracy'])} | "
            f"{pct(gt and gt['accuracy'])} | {pct(gt and gt['balanced_accuracy'])} | {drop} | "
            f"{_fmt_s(p)} / {_fmt_s(g)} | {_round(timing.get('batch6_ms'), 2) or '–'} | "
            f"{_round(timing.get('per_window_large_us'), 1) or '–'} |")
    lines += ["", "(inference times: measured on the generalization run where it exists.)", "",
              "## Recall % per class", ""]
    for p in PROTOCOL_HOP:
        rows = [(m, runs[(p, m)]) for m in METHODS if runs[(p, m)] is not None]
        if rows:
            lines += [f"### {PROTOCOL_TEXT[p]}", ""] + per_class_table(rows, "method") + [""]
    extra = {"compare_variants.md": "DCNN input variants (a), (b), (c) on both protocols",
             "seeds_dcnn.md": "DCNN from 10 random initialisations", "compare_noise.md": "accuracy against SNR",
             "lr_adam.md": "the seed's Adam lr 0.2 / decay 0.99", "window_sweep.md": "N1 against detection delay"}
    present = [f"- {name}: {text}" for name, text in extra.items() if (settings.results / name).is_file()]
    if present:
        lines += ["## More", ""] + present
    write_markdown(settings.results / "compare_methods.md", lines)


def _fmt_s(run: Run | None) -> str:
    return "–" if run is None else f"{run.result.get('train_s', float('nan')):.0f}"


def load_run(settings: Settings, protocol: str, name: str) -> Run | None:
    path = settings.cache / protocol / name / "result.json"
    return Run(path.parent, json.loads(path.read_text())) if path.is_file() else None


def stage_variants(settings: Settings, windows: WindowCache, started: float) -> None:
    runs = {(p, v): train_run(settings, windows, p, "DCNN", variant=v) for p in PROTOCOL_HOP for v in VARIANTS}
    write_csv(settings.results / "compare_variants.csv", [run_row(r) for r in runs.values()])
    lines = markdown_header("DCNN input variants on both protocols", settings, time.perf_counter() - started, [
        f"DCNN, N1 = {DEFAULT_WINDOW}, training seed 0, TrainConfig defaults (threads 1). (a) Fusion(mode='fused'): "
        "the paper's scalar a·ΔSensor + b·τ of the target joint; (b) two_channel: a·ΔSensor and b·τ of the target "
        "joint as two channels; (c) two_channel + context: both channels of all six joints, target first, plus a "
        "one-hot of the target (18 channels)."])
    lines += ["| variant | channels | paper: accuracy % | paper: balanced % | generalization: accuracy % | "
              "generalization: balanced % | train s paper / gen. |", "|---|---|---|---|---|---|---|"]
    channels = {"a": 1, "b": 2, "c": 18}
    for v in VARIANTS:
        p, g = runs[("paper", v)], runs[("generalization", v)]
        pt, gt = p.result.get("test"), g.result.get("test")
        lines.append(f"| {VARIANT_TEXT[v]} | {channels[v]} | {pct(pt and pt['accuracy'])} | "
                     f"{pct(pt and pt['balanced_accuracy'])} | {pct(gt and gt['accuracy'])} | "
                     f"{pct(gt and gt['balanced_accuracy'])} | {_fmt_s(p)} / {_fmt_s(g)} |")
    for p in PROTOCOL_HOP:
        lines += ["", f"Recall % per class, {PROTOCOL_TEXT[p]}:", ""]
        lines += per_class_table([(VARIANT_TEXT[v], runs[(p, v)]) for v in VARIANTS], "variant")
    write_markdown(settings.results / "compare_variants.md", lines)


def stage_seeds(settings: Settings, windows: WindowCache, started: float) -> None:
    seeds = SEEDS[:3] if settings.quick else SEEDS
    rows, summary = [], []
    for protocol in settings.seed_protocols:
        runs = [train_run(settings, windows, protocol, "DCNN", seed=s) for s in seeds]
        ok = [r for r in runs if r.result["status"] == "ok"]
        rows += [run_row(r) for r in runs]
        acc = np.array([r.result["test"]["accuracy"] for r in ok])
        bal = np.array([r.result["test"]["balanced_accuracy"] for r in ok])
        secs = np.array([r.result["train_s"] for r in ok])
        summary.append((protocol, len(runs), len(ok), acc, bal, secs))
    write_csv(settings.results / "seeds_dcnn.csv", rows)
    lines = markdown_header("DCNN from 10 random initialisations", settings, time.perf_counter() - started, [
        f"DCNN, input {VARIANT_TEXT[COMPARISON_VARIANT]}, N1 = {DEFAULT_WINDOW}; training seeds {list(seeds)} (the seed "
        "sets the initial weights and the order of the epochs' windows; the split is fixed: paper split seed "
        f"{PAPER_SPLIT_SEED}, generalization by episode). The seed paper reports every one of its 10 trainings "
        "above 99 %, the lowest 99.6 % (paper protocol)."])
    lines += ["| protocol | runs (ok) | accuracy % min | mean | max | balanced % min | mean | max | train s mean |",
              "|---|---|---|---|---|---|---|---|---|"]
    for protocol, n, n_ok, acc, bal, secs in summary:
        if not n_ok:
            lines.append(f"| {PROTOCOL_TEXT[protocol]} | {n} (0) | – | – | – | – | – | – | – |")
            continue
        lines.append(f"| {PROTOCOL_TEXT[protocol]} | {n} ({n_ok}) | {pct(acc.min())} | {pct(acc.mean())} | "
                     f"{pct(acc.max())} | {pct(bal.min())} | {pct(bal.mean())} | {pct(bal.max())} | {secs.mean():.0f} |")
    lines += ["", "| protocol | seed | accuracy % | balanced % | epochs | best epoch | train s |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['protocol']} | {row['seed']} | {pct(row['accuracy'])} | {pct(row['balanced_accuracy'])} | "
                     f"{row['epochs_run']} | {row['best_epoch']} | {row['train_s']} |")
    write_markdown(settings.results / "seeds_dcnn.md", lines)


def stage_lr(settings: Settings, windows: WindowCache, started: float) -> None:
    """The seed's Adam (lr 0.2, x0.99 per epoch) against the project's TrainConfig defaults,
    everything else equal: on the paper protocol with the paper's input (a), and on the
    generalization protocol with the shipped input (c)."""
    defaults = TrainConfig()
    cases = [("paper", "a"), ("generalization", "c")]
    settings_list = [("project", "", {}), ("seed paper", "lr0.2_d0.99", SEED_PAPER_LR),
                     ("lr 0.01 (between)", "lr0.01_d0.99", {"lr": 0.01, "lr_decay": 0.99}),
                     ("project lr, seed's slower decay", "lr0.001_d0.99", {"lr": 0.001, "lr_decay": 0.99})]
    runs = []
    for protocol, variant in cases:
        for text, tag, overrides in settings_list:
            if protocol == "generalization" and tag in ("lr0.01_d0.99", "lr0.001_d0.99"):
                continue  # the in-between settings only on the cheap protocol
            runs.append((protocol, variant, text, train_run(settings, windows, protocol, "DCNN", variant=variant,
                                                            tag=tag, **overrides)))
    write_csv(settings.results / "lr_adam.csv", [run_row(r) for *_, r in runs])
    lines = markdown_header("Adam at the seed paper's learning rate", settings, time.perf_counter() - started, [
        f"DCNN, N1 = {DEFAULT_WINDOW}, seed 0. Project: TrainConfig defaults (Adam lr {defaults.lr:g}, x{defaults.lr_decay:g} "
        f"per epoch, L2 {defaults.weight_decay:g}, {defaults.epochs} epochs, early stop after {defaults.patience} "
        "epochs without a better validation loss, best-validation weights restored). Seed paper: Adam lr 0.2, "
        "x0.99 per epoch; everything else the same. A run whose loss turns non-finite is stopped by "
        "training.fit and reported as diverged."])
    lines += ["| protocol | input | optimiser | lr | decay | status | epochs | best epoch | final train loss | "
              "best val loss | val acc % at best | test accuracy % | test balanced % |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for protocol, variant, text, run in runs:
        r = run.result
        history = (r.get("fit") or {}).get("history") or []
        best = min(history, key=lambda e: e["val_loss"]) if history else None
        cfg = r.get("config") or {}
        test = r.get("test")
        cells = [protocol, variant, text, cfg.get("lr"), cfg.get("lr_decay"), r["status"],
                 len(history) if history else "–", best["epoch"] if best else "–",
                 f"{history[-1]['train_loss']:.4f}" if history else "–",
                 f"{best['val_loss']:.4f}" if best else "–", pct(best["val_acc"]) if best else "–",
                 pct(test and test["accuracy"]), pct(test and test["balanced_accuracy"])]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        if r["status"] != "ok":
            lines.append(f"| | | ↳ {r.get('error', '')} |" + " |" * 10)
    lines += ["", "Per-epoch curves: lr_curves.png; every epoch's figures: lr_adam.json."]
    write_markdown(settings.results / "lr_adam.md", lines)
    (settings.results / "lr_adam.json").write_text(json.dumps(
        [{"protocol": p, "variant": v, "optimiser": t, "status": r.result["status"], "config": r.result.get("config"),
          "history": (r.result.get("fit") or {}).get("history"), "error": r.result.get("error")}
         for p, v, t, r in runs], indent=1) + "\n")
    plot_lr(runs, settings.results / "lr_curves.png")


def plot_lr(runs: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for protocol, variant, text, run in runs:
        history = (run.result.get("fit") or {}).get("history") or []
        if not history:
            continue
        style = "-" if protocol == "paper" else "--"
        x = [e["epoch"] for e in history]
        axes[0].plot(x, [e["train_loss"] for e in history], style, label=f"{protocol} ({variant}): {text}")
        axes[1].plot(x, [e["val_acc"] for e in history], style, label=f"{protocol} ({variant}): {text}")
    axes[0].set_yscale("log")
    axes[0].set_ylabel("training cross-entropy")
    axes[1].set_ylabel("validation accuracy (balanced sample)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle("DCNN with Adam: the seed's lr 0.2 x0.99/epoch vs the project's 1e-3 x0.95/epoch", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", flush=True)


# How the noise power is set from the window: "power" = mean(x^2) (the usual SNR, as MATLAB's
# awgn 'measured': a channel's DC part counts as signal), "ac" = var(x) (relative to the
# window's fluctuation only: var(x) <= mean(x^2), so milder where a channel has a large DC part,
# e.g. the gravity torque).
NOISE_REFERENCES = {"power": "mean(x²)", "ac": "var(x)"}


def add_noise(x: np.ndarray, snr_db: float, signal_channels: int, rng: np.random.Generator,
              reference: str = "power") -> np.ndarray:
    """White Gaussian noise at `snr_db` on the first `signal_channels` channels of (B, C, N1):
    per window and channel, noise power = P / 10^(SNR / 10), P from NOISE_REFERENCES."""
    noisy = x.copy()
    signal = x[:, :signal_channels].astype(np.float64)
    power = np.mean(signal ** 2, axis=2, keepdims=True) if reference == "power" else \
        np.var(signal, axis=2, keepdims=True)
    std = np.sqrt(power / 10 ** (snr_db / 10))
    noisy[:, :signal_channels] = signal + std * rng.standard_normal(signal.shape)
    return noisy


def noisy_predictions(classifier: WindowClassifier, windows: WindowSet, snr_db: float | None,
                      reference: str = "power", batch_size: int = 512) -> np.ndarray:
    joints = windows.signals.shape[1]
    signal_channels = windows.channels - joints if windows.context else windows.channels
    out = np.empty(len(windows), dtype=np.int64)
    for b, s in enumerate(range(0, len(windows), batch_size)):
        idx = np.arange(s, min(s + batch_size, len(windows)))
        x = windows.batch(idx)
        if snr_db is not None:  # the same noise for every classifier: seeded per batch
            x = add_noise(x, snr_db, signal_channels, np.random.default_rng([NOISE_SEED, b, int(snr_db)]), reference)
        out[idx] = classifier.predict_proba(x).argmax(1)
    return out


def noise_key(reference: str, snr: float | None) -> str:
    if snr is None:
        return "clean"
    return f"{snr:g}" if reference == "power" else f"ac{snr:g}"


def stage_noise(settings: Settings, windows: WindowCache, started: float) -> None:
    rows = []
    for protocol in PROTOCOL_HOP:
        runs = [train_run(settings, windows, protocol, m) for m in METHODS]
        ws = windows.get(protocol, DEFAULT_WINDOW, COMPARISON_VARIANT)
        test = test_windows(ws, settings.quick)
        sample = test.subset(np.sort(balanced_epoch(test.label, NOISE_PER_CLASS, np.random.default_rng(NOISE_SEED))))
        for run in runs:
            if run.result["status"] != "ok":
                continue
            cache = run.directory / "noise.json"
            done = json.loads(cache.read_text()) if cache.is_file() else {}
            classifier = None
            for reference in NOISE_REFERENCES:
                for snr in SNRS_DB:
                    key = noise_key(reference, snr)
                    if key not in done:
                        classifier = classifier or run.classifier()
                        with threadpool_limits(CLEAN_THREADS):
                            torch.set_num_threads(CLEAN_THREADS)
                            predicted = noisy_predictions(classifier, sample, snr, reference)
                        s = summarize(sample.label, predicted)
                        done[key] = {"accuracy": s["accuracy"], "balanced_accuracy": s["balanced_accuracy"],
                                     "recall": {c: s["per_class"][c]["recall"] for c in CODES},
                                     "windows": len(sample)}
                        cache.write_text(json.dumps(done, indent=1) + "\n")
                        print(f"  noise {protocol} {run.result['method']} SNR {key}: balanced "
                              f"{done[key]['balanced_accuracy']:.4f}", flush=True)
                    if snr is None and reference != "power":
                        continue  # one clean row per method
                    rows.append({"protocol": protocol, "method": run.result["method"],
                                 "noise_reference": "–" if snr is None else NOISE_REFERENCES[reference],
                                 "snr_db": "clean" if snr is None else f"{snr:g}",
                                 "accuracy": done[key]["accuracy"], "balanced_accuracy": done[key]["balanced_accuracy"],
                                 "windows": done[key]["windows"]} | {f"recall_{c}": done[key]["recall"][c] for c in CODES})
    write_csv(settings.results / "compare_noise.csv", rows)
    lines = markdown_header("Accuracy against white Gaussian noise", settings, time.perf_counter() - started, [
        "Models of the comparison (input (c), N1 = 1024, seed 0), trained on clean data. Noise is added at TEST "
        "time to the fused classifier input (the 12 signal channels; not the one-hot target channels): per window "
        "and channel, zero-mean white Gaussian noise of power P/10^(SNR/10). Headline: P = mean(x²) over the "
        "window, the usual definition (MATLAB's awgn 'measured'; a channel's DC part counts as signal). Second "
        "table: P = var(x), relative to the window's fluctuation only; as var(x) <= mean(x²) it is milder on channels with a large "
        "DC part (the gravity torque). Why the fused input and not the raw streams: at 10 dB relative to the joint "
        "position (~0.1-1 rad) the noise would be tens of degrees, far beyond any encoder; relative to the "
        "classifier's own input the SNR says how much of what the model reads is noise. Test sample: "
        f"class-balanced, at most {NOISE_PER_CLASS} windows per class (so accuracy ≈ balanced accuracy here); "
        "the same noise for every method (seeded per batch)."])
    for reference, text in NOISE_REFERENCES.items():
        for protocol in PROTOCOL_HOP:
            lines += [f"### {PROTOCOL_TEXT[protocol]}, noise power from {text}: balanced accuracy % (accuracy %)", "",
                      "| method | clean | 30 dB | 20 dB | 10 dB |", "|---|---|---|---|---|"]
            for m in METHODS:
                cells = {r["snr_db"]: r for r in rows if r["protocol"] == protocol and r["method"] == m
                         and r["noise_reference"] in (text, "–")}
                lines.append(f"| {m} | " + " | ".join(
                    f"{pct(cells[k]['balanced_accuracy'], 1)} ({pct(cells[k]['accuracy'], 1)})" if k in cells else "–"
                    for k in ("clean", "30", "20", "10")) + " |")
            lines.append("")
    lines += ["Plot: noise_snr.png. Recall per class and SNR: compare_noise.csv."]
    write_markdown(settings.results / "compare_noise.md", lines)
    plot_noise(rows, settings.results / "noise_snr.png")


def plot_noise(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = ["clean", "30", "20", "10"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharey=True)
    for row, (reference, text) in enumerate(NOISE_REFERENCES.items()):
        for ax, protocol in zip(axes[row], PROTOCOL_HOP):
            for m in METHODS:
                cells = {r["snr_db"]: r["balanced_accuracy"] for r in rows if r["protocol"] == protocol
                         and r["method"] == m and r["noise_reference"] in (text, "–")}
                keys = [k for k in order if k in cells]
                ax.plot([order.index(k) for k in keys], [100 * cells[k] for k in keys], "o-", label=m)
            ax.set_xticks(range(len(order)), ["clean", "30 dB", "20 dB", "10 dB"])
            ax.set_title(f"{PROTOCOL_TEXT[protocol]}; noise power = {text} / 10^(SNR/10)", fontsize=8)
            ax.grid(alpha=0.3)
        axes[row][0].set_ylabel("balanced accuracy %")
    for ax in axes[1]:
        ax.set_xlabel("SNR of white Gaussian noise added to the fused input at test time")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", flush=True)


def stage_timing(settings: Settings, windows: WindowCache, started: float, rounds: int = 7) -> None:
    """Re-time every comparison model side by side. Each run's own timing was taken right after
    its training, under whatever load the shared machine had then; here the methods take turns,
    round after round, so a burst of load hits all of them, and the median over rounds is kept."""
    for protocol in PROTOCOL_HOP:
        runs = [r for r in (load_run(settings, protocol, run_name(m, COMPARISON_VARIANT, DEFAULT_WINDOW, 0))
                            for m in METHODS) if r is not None and r.result["status"] == "ok"]
        if not runs:
            continue
        test = test_windows(windows.get(protocol, DEFAULT_WINDOW, COMPARISON_VARIANT), settings.quick)
        classifiers = [(run, run.classifier()) for run in runs]
        samples: dict[str, list[dict]] = {run.result["method"]: [] for run in runs}
        with threadpool_limits(1):
            for _ in range(rounds):
                for run, classifier in classifiers:
                    samples[run.result["method"]].append(inference_timing(classifier, test, repeats=10))
        for run, _ in classifiers:
            s = samples[run.result["method"]]
            run.result["timing"] = {
                "batch6_ms": float(np.median([t["batch6_ms"] for t in s])),
                "batch6_p90_ms": float(np.median([t["batch6_p90_ms"] for t in s])),
                "large_batch": s[0]["large_batch"],
                "per_window_large_us": float(np.median([t["per_window_large_us"] for t in s])),
                "method": f"stage timing: {rounds} rounds taking turns, median; {command_line()}",
                "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
            (run.directory / "result.json").write_text(json.dumps(run.result, indent=1) + "\n")
            print(f"  timing {protocol} {run.result['method']}: {run.result['timing']['batch6_ms']:.2f} ms / 6 windows, "
                  f"{run.result['timing']['per_window_large_us']:.0f} us / window at 512", flush=True)
        stage_methods(settings, windows, protocol, started)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="compare_methods", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stage", choices=(*STAGES, "all"), default="all")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 epochs, subsampled; writes under data/")
    parser.add_argument("--paper-data", type=Path, default=REPO / "data/paper")
    parser.add_argument("--generalization-data", type=Path, default=REPO / "data/generalization")
    parser.add_argument("--seed-protocols", nargs="+", choices=list(PROTOCOL_HOP), default=["paper"],
                        help="protocols of the seeds stage (generalization: ~10 trainings of ~20 min on 1 core)")
    parser.add_argument("--results", type=Path, default=None, help="default results/ (quick: data/bench_quick/results)")
    parser.add_argument("--cache", type=Path, default=None, help="default data/bench_cache (quick: data/bench_quick/cache)")
    args = parser.parse_args(argv)
    quick_root = REPO / "data/bench_quick"
    settings = Settings(
        paper_data=args.paper_data, generalization_data=args.generalization_data,
        results=args.results or (quick_root / "results" if args.quick else REPO / "results"),
        cache=args.cache or (quick_root / "cache" if args.quick else REPO / "data/bench_cache"),
        quick=args.quick, seed_protocols=tuple(args.seed_protocols))
    settings.results.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(CLEAN_THREADS)
    windows = WindowCache(settings)
    stages = STAGES if args.stage == "all" else (args.stage,)
    for stage in stages:
        started = time.perf_counter()
        print(f"== stage {stage}", flush=True)
        if stage in PROTOCOL_HOP:
            stage_methods(settings, windows, stage, started)
        elif stage == "variants":
            stage_variants(settings, windows, started)
        elif stage == "seeds":
            stage_seeds(settings, windows, started)
        elif stage == "lr":
            stage_lr(settings, windows, started)
        elif stage == "noise":
            stage_noise(settings, windows, started)
        elif stage == "timing":
            stage_timing(settings, windows, started)
        combined_report(settings, windows, started)
        print(f"== stage {stage} done in {(time.perf_counter() - started) / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
