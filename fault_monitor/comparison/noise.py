"""White Gaussian noise at SNR 30 / 20 / 10 dB, two ways, on models trained on clean data.

- "input" (the previous table's definition, kept so the numbers compare): noise added at TEST
  time to the classifier input's signal channels, never to its indicator channels
  (InputSpec.indicator_channels: frozen flags, one-hot, command flag); per window and channel,
  power mean(x²) / 10^(SNR/10). For the residual input it perturbs residuals and estimates that
  no sensor could perturb that way (their z-scores, the per-window actuator fit).
- "streams" (physical): noise added to the RAW measured streams (sensor position, velocity,
  measured torque; per episode, joint and stream, power mean(x²) over the episode /
  10^(SNR/10)) before the front end: the test windows' signals are recomputed with
  windows.episode_signals from the noisy arrays, exactly what the monitor would compute. The
  commands (reference, commanded torque) stay clean: they are the controller's own numbers.

Both on a class-balanced sample of the test windows (at most NOISE_PER_CLASS per true class),
the same noise for every method (seeded per batch or per episode). Observable figures use the
clean windows' hidden modes: what the noise-free physics shows.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from fault_monitor.classifiers.base import WindowClassifier
from fault_monitor.comparison.runs import Run, test_windows
from fault_monitor.comparison.scores import figures
from fault_monitor.comparison.settings import INPUTS, PROTOCOL_HOP, PROTOCOL_TEXT, THREADS, Settings
from fault_monitor.comparison.stages import method_runs
from fault_monitor.comparison.store import WindowStore
from fault_monitor.comparison.tables import header, pct, write_csv, write_markdown
from fault_monitor.labels import CODES
from fault_monitor.training import balanced_epoch
from fault_monitor.windows import WindowSet, episode_signals

SNRS_DB = (30.0, 20.0, 10.0)
NOISE_SEED = 1234
NOISE_PER_CLASS = 1000
NOISY_STREAMS = ("q_sensor", "v_sensor", "tau_meas")
ROUTES = {"input": "noise on the classifier input (test time, previous definition)",
          "streams": "noise on the raw measured streams, before the front end (physical)"}


def add_input_noise(x: np.ndarray, snr_db: float, indicators: list[int], rng: np.random.Generator) -> np.ndarray:
    """(B, C, N1) windows with white noise of power mean(x²)/10^(SNR/10) on every non-indicator channel."""
    signal = np.setdiff1d(np.arange(x.shape[1]), indicators)
    noisy = x.copy()
    part = x[:, signal].astype(np.float64)
    std = np.sqrt(np.mean(part ** 2, axis=2, keepdims=True) / 10 ** (snr_db / 10))
    noisy[:, signal] = part + std * rng.standard_normal(part.shape)
    return noisy


def input_noise_predictions(classifier: WindowClassifier, windows: WindowSet, snr_db: float,
                            batch_size: int = 512) -> np.ndarray:
    out = np.empty(len(windows), dtype=np.int64)
    for b, s in enumerate(range(0, len(windows), batch_size)):
        idx = np.arange(s, min(s + batch_size, len(windows)))
        rng = np.random.default_rng([NOISE_SEED, b, int(snr_db)])   # the same noise for every classifier
        x = add_input_noise(windows.batch(idx), snr_db, windows.spec.indicator_channels, rng)
        out[idx] = classifier.predict_proba(x).argmax(1)
    return out


def noisy_streams(arrays: dict[str, np.ndarray], snr_db: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Return an episode's arrays with white noise on the measured streams, per joint relative to its power."""
    out = dict(arrays)
    for name in NOISY_STREAMS:
        x = arrays[name].astype(np.float64)
        std = np.sqrt(np.mean(x ** 2, axis=0, keepdims=True) / 10 ** (snr_db / 10))
        out[name] = x + std * rng.standard_normal(x.shape)
    return out


def stream_noise_windows(store: WindowStore, protocol: str, windows: WindowSet, snr_db: float) -> WindowSet:
    """Return the same windows with signals recomputed by the front end from noisy raw streams."""
    dataset = store.dataset(protocol)
    names = tuple(dataset.header["joint_names"])
    records = {r.episode_id: r for r in dataset.records}
    rows = np.unique(windows.stream)
    episode_of = dict(zip(windows.stream.tolist(), windows.episode.tolist()))
    signals = np.zeros((len(rows), *windows.signals.shape[1:]), dtype=np.float32)
    for i, row in enumerate(rows.tolist()):
        record = records[episode_of[row]]
        rng = np.random.default_rng([NOISE_SEED, record.episode_id, int(snr_db)])
        noisy = noisy_streams(dataset.load(record), snr_db, rng)
        s = episode_signals(record, noisy, windows.spec, names)
        signals[i, ..., : s.shape[-1]] = s
    return replace(windows, signals=signals, stream=np.searchsorted(rows, windows.stream).astype(np.int32))


def noise_sample(store: WindowStore, protocol: str, variant: str, window: int, quick: bool) -> WindowSet:
    test = test_windows(store.get(protocol, window, variant), quick)
    return test.subset(np.sort(balanced_epoch(test.truth, NOISE_PER_CLASS, np.random.default_rng(NOISE_SEED))))


def run_noise(store: WindowStore, protocol: str, runs: list[Run], variant: str, window: int, quick: bool) -> None:
    """Fill each run's noise.json (clean, input and stream noise at every SNR) where missing."""
    sample = noise_sample(store, protocol, variant, window, quick)
    hidden = store.evaluation_hidden(protocol, sample)
    done = {run.directory.name: _read(run) for run in runs}
    models: dict[str, WindowClassifier] = {}
    cases = [("clean", None, None)] + [(f"{route}{snr:g}", route, snr) for route in ROUTES for snr in SNRS_DB]
    for key, route, snr in cases:
        todo = [run for run in runs if key not in done[run.directory.name]]
        if not todo:
            continue
        windows = stream_noise_windows(store, protocol, sample, snr) if route == "streams" else sample
        for run in todo:
            model = models.setdefault(run.directory.name, run.classifier())
            with threadpool_limits(THREADS):
                torch.set_num_threads(THREADS)
                predicted = input_noise_predictions(model, windows, snr) if route == "input" else \
                    model.predict_windows(windows).argmax(1)
            done[run.directory.name][key] = figures(sample.truth, predicted, hidden)
            (run.directory / "noise.json").write_text(json.dumps(done[run.directory.name], indent=1) + "\n")
            print(f"  noise {protocol} {run.directory.name} {key}: balanced "
                  f"{done[run.directory.name][key]['balanced_accuracy']:.4f}", flush=True)


def _read(run: Run) -> dict:
    path = run.directory / "noise.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def stage_noise(settings: Settings, store: WindowStore, started: float, load: str) -> None:
    rows = []
    # the asked protocols are computed; any other keeps the figures its cached runs already hold
    for protocol in (p for p in PROTOCOL_HOP if p in settings.noise_protocols or store.available(p)):
        asked = protocol in settings.noise_protocols
        runs = [(text, run) for text, run in method_runs(settings, store, protocol, train=asked) if run.ok]
        for variant in dict.fromkeys(run.result["variant"] for _, run in runs) if asked else ():
            chosen = [run for _, run in runs if run.result["variant"] == variant]
            run_noise(store, protocol, chosen, variant, chosen[0].result["window"], settings.quick)
        for text, run in runs:
            for key, figs in _read(run).items():
                route = next((r for r in ROUTES if key.startswith(r)), "clean")
                rows.append({"protocol": protocol, "method": text, "route": route,
                             "snr_db": key.removeprefix(route) if route != "clean" else "clean",
                             "accuracy": figs["accuracy"], "balanced_accuracy": figs["balanced_accuracy"],
                             "observable_balanced_accuracy": figs["observable_balanced_accuracy"],
                             "windows": figs["windows"]} | {f"recall_{c}": figs["recall"][c] for c in CODES})
    write_csv(settings.results / "compare_noise.csv", rows)
    write_noise_report(settings, rows, time.perf_counter() - started, load)
    from fault_monitor.comparison.plots import plot_noise

    plot_noise(rows, settings.results / "noise_snr.png")


def write_noise_report(settings: Settings, rows: list[dict], seconds: float, load: str) -> None:
    notes = [f"Models of the comparison (input {INPUTS['e'].text}, and the DCNN on (c)), N1 and seed as there, "
             "trained on clean data. Two kinds of noise, both white Gaussian at the given SNR:", ""]
    notes += [f"- **{route}**: {text}." for route, text in ROUTES.items()]
    notes += ["", "Input noise: per window and channel, power mean(x²)/10^(SNR/10), on every channel except the "
              "indicators (frozen flags, one-hot, command flag). Stream noise: per episode, joint and stream "
              "(position, velocity, measured torque), power mean(x²) over the episode / 10^(SNR/10); the residual "
              "front end (or Eq. 12) then runs on the noisy streams. At 10 dB relative to a joint angle of about "
              "1 rad that is a noise of ~0.3 rad per sample, far beyond any encoder: the stream figures say where "
              "the physics breaks, not how a real sensor behaves. Test sample: class-balanced, at most "
              f"{NOISE_PER_CLASS} windows per true class; observable balanced uses the clean windows' hidden modes."]
    lines = header("Accuracy against white Gaussian noise", settings, load, seconds, notes)
    for route, text in ROUTES.items():
        for protocol in dict.fromkeys(r["protocol"] for r in rows):
            lines += [f"### {PROTOCOL_TEXT[protocol]}: {text}", "", "balanced % / observable balanced %", "",
                      "| method (input) | clean | 30 dB | 20 dB | 10 dB |", "|---|---|---|---|---|"]
            for method in dict.fromkeys(r["method"] for r in rows if r["protocol"] == protocol):
                cells = {r["snr_db"]: r for r in rows if r["protocol"] == protocol and r["method"] == method
                         and r["route"] in (route, "clean")}
                lines.append(f"| {method} | " + " | ".join(
                    f"{pct(cells[k]['balanced_accuracy'], 1)} / {pct(cells[k]['observable_balanced_accuracy'], 1)}"
                    if k in cells else "–" for k in ("clean", "30", "20", "10")) + " |")
            lines.append("")
    lines += ["Plot: noise_snr.png. Accuracy and recall per class at every SNR: compare_noise.csv."]
    write_markdown(settings.results / "compare_noise.md", lines)
