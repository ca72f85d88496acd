"""The window length N1 against the detection delay it implies, MEASURED online.

For each N1 the DCNN on the shipped input (e), or on another residual input variant (d: the
target joint's channels alone), is trained on the generalization protocol with
the shipped recipe (runs.train_run: shared with the comparison at N1 = DEFAULT_WINDOW),
written as a model file with the operating point `train` would choose
(model_metadata.choose_operating_point), and every TEST episode is replayed through
fault_monitor.pipeline.MonitorPipeline by pipeline.feed.feed_arrays: the CDR bytes of
/joint_states and /joint_commands, sample k stamped (k + 1) ms, the default PipelineConfig
(hop 50, debounce 3), the episode's own robot model (the payload the controller was told).
scoring.Scorer takes the truth from the episodes' per-sample labels (add_truth_series) and
the debounced label of every hop.

Figures: detection rate over all onsets and over OBSERVABLE onsets (an onset whose fault
shows, with no indistinguishable twin, in at least one of that joint's offline test windows),
median / p95 delay from the onset (detected observable onsets), false alarms on healthy
joints while the whole arm is healthy (per joint-hour), bystander false alarms on healthy
joints while another joint is faulty, and changes to a wrong fault. Settling time: the larger
of 1500 ms and N1 + debounce x hop (scoring.py's definition of latency, not an alarm).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fault_monitor.comparison.runs import Run
from fault_monitor.comparison.scores import prediction_figures
from fault_monitor.comparison.settings import INPUTS, NEW_INPUT
from fault_monitor.comparison.store import WindowStore, digest
from fault_monitor.dataset import Dataset, EpisodeRecord
from fault_monitor.labels import CODES, FAULTS, HEALTHY
from fault_monitor.metrics import observable_windows
from fault_monitor.model_io import LoadedModel, load_model, save_model
from fault_monitor.model_metadata import choose_operating_point
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import feed_arrays
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.scoring import ScoreReport, Scorer

PROTOCOL = "generalization"
DEFAULT_SETTLE_MS = 1500.0
MS = 1_000_000


def export_model(run: Run, store: WindowStore) -> LoadedModel:
    """Return the run's DCNN as a model file (model_io format) with train's operating point; written once."""
    path = run.directory / "dcnn.pt"
    if not path.is_file():
        module = run.classifier().module
        windows = store.get(PROTOCOL, run.result["window"], run.result["variant"])
        point = choose_operating_point(module, windows.of_split("train"), windows.of_split("val"))
        dataset = store.dataset(PROTOCOL)
        save_model(module, path, {
            "architecture": "DCNN", "window": run.result["window"], "channels": windows.spec.channels,
            "input": windows.spec.to_dict(), "joint_names": dataset.header["joint_names"],
            "observability": store.observability(PROTOCOL, run.result["window"]).to_dict(),
            "operating_point": point, "protocol": dataset.protocol, "dataset": run.result.get("dataset"),
            "training": run.result.get("config"), "metrics": {"test": run.result.get("test")},
            "command": run.result.get("command")})
    return load_model(path)


def replay_episode(model: LoadedModel, dataset: Dataset, record: EpisodeRecord, config: PipelineConfig,
                   scorers: list[Scorer]) -> int:
    """One episode through the pipeline as bytes; truth and labels into the scorers. Returns its samples."""
    arrays = dataset.load(record)
    names = tuple(dataset.header["joint_names"])
    samples = arrays["label"].shape[0]
    stamps = (np.arange(samples, dtype=np.int64) + 1) * MS
    keys = [f"e{record.episode_id:04d}/{name}" for name in names]
    for j, key in enumerate(keys):
        for scorer in scorers:
            scorer.add_truth_series(key, stamps, arrays["label"][:, j])
    robot = build_robot_model(None, names, RobotParameters(payload_kg=float(record.spec["payload_kg"])))
    pipeline = MonitorPipeline(model, config, robot=robot)
    for stamp, verdicts in feed_arrays(pipeline, stamps, names, arrays).hops:
        for key, verdict in zip(keys, verdicts):
            for scorer in scorers:
                scorer.add_prediction(key, stamp, verdict.label)
    return samples


def exposure(labels: np.ndarray, first: int) -> tuple[float, float]:
    """Joint-ms of healthy joints while the arm is healthy, and while another joint is faulty, from sample `first`."""
    part = labels[first:] == HEALTHY.class_id
    arm_healthy = part.all(axis=1)
    return float(part[arm_healthy].sum()), float(part[~arm_healthy].sum())


def classify_alarms(report: ScoreReport, scorer: Scorer) -> dict[str, int]:
    """Count false alarms on healthy joints (arm healthy / a neighbour faulty) and changes to a wrong fault."""
    counts = {"healthy_arm": 0, "bystander": 0, "wrong_fault": 0}
    for alarm in report.false_alarms:
        if alarm.truth != HEALTHY.code:
            counts["wrong_fault"] += 1
            continue
        episode = alarm.joint.split("/")[0]
        others = [k for k in scorer.truth if k.startswith(episode + "/") and k != alarm.joint]
        faulty = any((t := scorer.truth_at(k, alarm.stamp_ns)) is not None and t[0].is_fault for k in others)
        counts["bystander" if faulty else "healthy_arm"] += 1
    return counts


def observable_onsets(predictions: dict[str, np.ndarray], names: tuple[str, ...]) -> set[tuple[str, str]]:
    """(episode/joint key, fault code) whose fault shows without a twin in some offline test window."""
    seen = observable_windows(predictions["truth"], predictions["hidden"]) & (predictions["truth"] != HEALTHY.index)
    return {(f"e{e:04d}/{names[j]}", CODES[t]) for e, j, t in
            zip(predictions["episode"][seen].tolist(), predictions["joint"][seen].tolist(),
                predictions["truth"][seen].tolist())}


def replay(run: Run, store: WindowStore, episodes: list[EpisodeRecord], config: PipelineConfig) -> dict:
    """Every episode through the pipeline; the figures of the sweep's table."""
    model = export_model(run, store)
    dataset = store.dataset(PROTOCOL)
    names = tuple(dataset.header["joint_names"])
    settle = max(DEFAULT_SETTLE_MS, model.window + config.debounce * config.hop)
    scorer = Scorer(settle_ms=settle)
    healthy_ms = bystander_ms = 0.0
    started = time.perf_counter()
    for n, record in enumerate(episodes):
        replay_episode(model, dataset, record, config, [scorer])
        h, b = exposure(dataset.load_labels(record), model.window)
        healthy_ms, bystander_ms = healthy_ms + h, bystander_ms + b
        if (n + 1) % 20 == 0:
            print(f"    replayed {n + 1}/{len(episodes)} episodes ({time.perf_counter() - started:.0f} s)", flush=True)
    report = scorer.report()
    observable = observable_onsets(run.predictions(), names)
    events = [e for e in report.events if (e.joint, e.label) in observable]
    delays = np.array([e.delay_ms for e in events if e.detected], dtype=float)
    by_label = {f.code: {"events": sum(e.label == f.code for e in report.events),
                         "observable": sum(e.label == f.code for e in events),
                         "detected": sum(e.label == f.code and e.detected for e in events)} for f in FAULTS}
    alarms = classify_alarms(report, scorer)
    return {"episodes": len(episodes), "events": len(report.events), "observable_events": len(events),
            "detected_all": sum(e.detected for e in report.events), "detected_observable": int(delays.size),
            "median_delay_ms": float(np.median(delays)) if delays.size else None,
            "p95_delay_ms": float(np.percentile(delays, 95)) if delays.size else None,
            "alarms": alarms, "healthy_joint_hours": healthy_ms / 3.6e6, "bystander_joint_hours": bystander_ms / 3.6e6,
            "settle_ms": settle, "hop_accuracy": report.accuracy, "hops_scored": report.hops_scored,
            "by_label": by_label, "replay_s": time.perf_counter() - started, "model_id": model.model_id,
            "operating_point_alpha": model.meta["operating_point"]["alpha"],
            "pipeline": {"hop": config.hop, "debounce": config.debounce,
                         "confidence_threshold": config.confidence_threshold}}


def package_code() -> str:
    """Return a digest of every fault_monitor source: a cached replay is stale once any of them changes.

    The replay runs the pipeline, the residual front end, the observability rules, the model
    loader and the scorer, all of fault_monitor; a change anywhere replays again (minutes per N1).
    """
    import fault_monitor as package

    root = Path(package.__file__).parent
    return digest({str(path.relative_to(root)): path.read_text() for path in sorted(root.rglob("*.py"))})


def sweep_row(run: Run, store: WindowStore, episodes: list[EpisodeRecord], config: PipelineConfig) -> dict:
    """One N1's figures: offline windows (raw and at the operating point) and the cached online replay."""
    import json

    key = {"episodes": [r.episode_id for r in episodes], "hop": config.hop, "debounce": config.debounce,
           "confidence_threshold": config.confidence_threshold, "model": run.result.get("key"),
           "package_code": package_code()}
    cache = run.directory / "replay.json"
    cached = json.loads(cache.read_text()) if cache.is_file() else None
    if cached is None or cached.get("key") != key:
        print(f"  replaying {len(episodes)} test episodes through MonitorPipeline (N1 = {run.result['window']}) ...",
              flush=True)
        cached = {"key": key, "result": replay(run, store, episodes, config)}
        cache.write_text(json.dumps(cached, indent=1) + "\n")
    r = cached["result"]
    raw = run.figures
    at_point = prediction_figures(run.predictions(), export_model(run, store).log_prior)
    alarms = r["alarms"]
    fit = run.result.get("fit") or {}
    row = {"N1": run.result["window"], "status": "ok", "window_accuracy": raw["accuracy"],
           "window_balanced_accuracy": raw["balanced_accuracy"],
           "window_observable_balanced_accuracy": raw["observable_balanced_accuracy"],
           "window_set_accuracy": raw["set_accuracy"], "window_mean_set_size": raw["mean_set_size"],
           "operating_point_alpha": r["operating_point_alpha"],
           "window_balanced_at_operating_point": at_point["balanced_accuracy"],
           "window_observable_balanced_at_operating_point": at_point["observable_balanced_accuracy"],
           "episodes": r["episodes"], "fault_events": r["events"], "observable_events": r["observable_events"],
           "detection_rate_all": r["detected_all"] / r["events"] if r["events"] else None,
           "detection_rate_observable": r["detected_observable"] / r["observable_events"]
           if r["observable_events"] else None,
           "median_delay_ms": r["median_delay_ms"], "p95_delay_ms": r["p95_delay_ms"],
           "false_alarms_healthy_arm": alarms["healthy_arm"],
           "false_alarms_per_healthy_joint_hour": alarms["healthy_arm"] / r["healthy_joint_hours"]
           if r["healthy_joint_hours"] else None,
           "bystander_false_alarms": alarms["bystander"],
           "bystander_false_alarms_per_joint_hour": alarms["bystander"] / r["bystander_joint_hours"]
           if r["bystander_joint_hours"] else None,
           "wrong_fault_changes": alarms["wrong_fault"], "settle_ms": r["settle_ms"], "hop_accuracy": r["hop_accuracy"],
           "infer_batch6_ms": (run.result.get("timing") or {}).get("batch6_ms"), "train_s": run.result["train_s"],
           "epochs_run": fit.get("epochs_run"), "replay_s": r["replay_s"], "model_id": r["model_id"]}
    return row | {f"detected_{c}": f"{v['detected']}/{v['observable']} ({v['events']})"
                  for c, v in r["by_label"].items()}


def sweep_name(variant: str) -> str:
    """Return the results' file stem: window_sweep for the shipped input (e), window_sweep_<variant> otherwise."""
    return "window_sweep" if variant == NEW_INPUT else f"window_sweep_{variant}"


def stage_sweep(settings, store: WindowStore, windows: list[int], max_episodes: int | None, seed: int = 0,
                variant: str = NEW_INPUT) -> None:
    """Train (or reuse) the DCNN on `variant` at every N1, replay the test episodes, write results/<sweep_name>.*."""
    from fault_monitor.comparison.plots import plot_sweep
    from fault_monitor.comparison.runs import train_run
    from fault_monitor.comparison.settings import load_average
    from fault_monitor.comparison.tables import write_csv

    started, load = time.perf_counter(), load_average()
    dataset = store.dataset(PROTOCOL)
    subset = store.episodes(PROTOCOL)
    episodes = [r for r in dataset.records if r.split == "test" and (subset is None or r.episode_id in subset)]
    episodes = episodes[:max_episodes]
    config = PipelineConfig(joints=tuple(dataset.header["joint_names"]))
    rows, runs = [], []
    for n1 in sorted(windows):
        print(f"== N1 = {n1}", flush=True)
        run = train_run(settings, store, PROTOCOL, "DCNN", variant=variant, window=n1, seed=seed)
        rows.append(sweep_row(run, store, episodes, config) if run.ok else {"N1": n1, "status": run.result["status"]})
        runs.append(run)
    name = sweep_name(variant)
    write_csv(settings.results / f"{name}.csv", rows)
    write_sweep_report(settings, rows, runs, config, len(episodes), time.perf_counter() - started, load, variant)
    plot_sweep(rows, settings.results / f"{name}.png")


def write_sweep_report(settings, rows: list[dict], runs: list[Run], config: PipelineConfig, episodes: int,
                       seconds: float, load: str, variant: str = NEW_INPUT) -> None:
    from fault_monitor.comparison.tables import header, number, pct, recall_table, recipe_text, write_markdown

    ok = [r for r in rows if r.get("status") == "ok"]
    notes = [f"DCNN, input {INPUTS[variant].text}, generalization dataset (split by episode), training "
             f"seed {runs[0].result['seed'] if runs else '–'}, hop 64, recipe {recipe_text(runs[0]) if runs else '–'}, "
             f"train's command dropout and calibrations. Online: {episodes} test episodes replayed through "
             f"MonitorPipeline by pipeline.feed.feed_arrays (hop {config.hop}, debounce {config.debounce}, confidence "
             f"{config.confidence_threshold}, the operating point train would choose), scored by scoring.Scorer.",
             "", "A detection is the first hop whose debounced label equals the injected fault; its delay counts from "
             "the onset (filling the window with faulty samples, the debounce and the hop included). Observable "
             "onsets: the fault shows without a twin in at least one offline test window of that joint. False "
             "alarms (outside the settling time): a change of the debounced label to a fault the truth does not "
             "have; 'healthy arm': on a healthy joint of a healthy arm, per joint-hour of healthy arm; 'bystander': "
             "on a healthy joint while another joint is faulty; 'wrong fault': on the faulty joint, another fault. "
             "Window figures: the offline test split (hop 64, all joints, raw softmax; 'at op.': with the "
             "operating point)."]
    title = "Window length N1 against detection delay (measured)"
    if variant != NEW_INPUT:
        title += f", input {INPUTS[variant].text}"
    lines = header(title, settings, load, seconds, notes)
    lines += ["| N1 | window balanced % | observable balanced % | at op.: balanced / observable % | detection rate "
              "%, observable onsets (all) | median delay ms | p95 delay ms | false alarms per healthy joint-hour "
              "(count) | bystander false alarms (per joint-hour) | wrong-fault changes | hop accuracy % | train s |",
              "|---" * 12 + "|"]
    for r in ok:
        lines.append(
            f"| {r['N1']} | {pct(r['window_balanced_accuracy'])} | {pct(r['window_observable_balanced_accuracy'])} | "
            f"{pct(r['window_balanced_at_operating_point'])} / "
            f"{pct(r['window_observable_balanced_at_operating_point'])}"
            f" | {pct(r['detection_rate_observable'], 1)} ({pct(r['detection_rate_all'], 1)}) | "
            f"{number(r['median_delay_ms'], 0)} | {number(r['p95_delay_ms'], 0)} | "
            f"{number(r['false_alarms_per_healthy_joint_hour'], 1)} ({r['false_alarms_healthy_arm']}) | "
            f"{r['bystander_false_alarms']} ({number(r['bystander_false_alarms_per_joint_hour'], 1)}) | "
            f"{r['wrong_fault_changes']} | {pct(r['hop_accuracy'], 1)} | {r['train_s']:.0f} |")
    lines += [f"| {r['N1']} | {r['status']} |" + " |" * 10 for r in rows if r.get("status") != "ok"]
    lines += ["", "Detected / observable onsets (all onsets), per fault:", "",
              "| N1 | " + " | ".join(f.code for f in FAULTS) + " |", "|---" * (len(FAULTS) + 1) + "|"]
    lines += [f"| {r['N1']} | " + " | ".join(r[f"detected_{f.code}"] for f in FAULTS) + " |" for r in ok]
    good = [(f"N1 = {run.result['window']}", run) for run in runs if run.ok]
    lines += ["", "Window recall % per class (offline, test split, against the truth):", ""]
    lines += recall_table(good, "N1") + ["", "Window recall % per class, observable windows:", ""]
    lines += recall_table(good, "N1", observable=True)
    write_markdown(settings.results / f"{sweep_name(variant)}.md", lines)
