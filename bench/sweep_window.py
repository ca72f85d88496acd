"""Issue 3: the window length N1 against the detection delay it implies, MEASURED online.

    .venv/bin/python bench/sweep_window.py                       # N1 = 256 512 1024 2048
    .venv/bin/python bench/sweep_window.py --windows 512 1024    # a subset (cached runs reused)
    .venv/bin/python bench/sweep_window.py --quick               # smoke run

For each N1: the DCNN with input (c) two_channel + context is trained on the
generalization dataset (hop 64, split by episode, seed 0; the run is shared with and
cached like bench/compare_methods.py's), written with model_io.save_model, and every TEST
episode's raw streams are fed through fault_monitor.pipeline.MonitorPipeline exactly as
the monitor gets them: /joint_commands = (q_ref,) and /joint_states = (q_sensor,
tau_meas), sample k stamped (k + 1) ms (stamp 0 is invalid), pushed in blocks of 500
samples with process() after each. The default PipelineConfig (hop 50, debounce 3,
confidence 0.6). fault_monitor.scoring.Scorer gets the truth from the episodes'
per-sample `label` arrays (add_truth at every change) and the verdicts' debounced label
per hop, and yields detection rate, detection delays (median, p95: from the fault's
onset to the first hop whose debounced label is the true fault) and false alarms.

Settling time of the scorer (no false alarm counted right after a truth change): the
larger of the scorer's default 1500 ms and N1 + debounce x hop, the lag a correct
monitor with this window has by construction (scoring.py's definition); the table also
counts every change to a wrong fault label with no settling time at all.

Writes results/window_sweep.csv, .md and .png; per-N1 replays are cached in the run's
directory (replay.json).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_methods import (REPO, Settings, WindowCache, command_line, machine, markdown_header, pct,  # noqa: E402
                             train_run, write_csv, write_markdown)

from fault_monitor.dataset import Dataset  # noqa: E402
from fault_monitor.fusion import Fusion  # noqa: E402
from fault_monitor.labels import CODES, FAULTS  # noqa: E402
from fault_monitor.model_io import load_model, save_model  # noqa: E402
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig, feed_streams  # noqa: E402
from fault_monitor.scoring import Scorer  # noqa: E402

WINDOWS = (256, 512, 1024, 2048)
BLOCK = 500          # samples pushed per stream between process() calls
DEFAULT_SETTLE_MS = 1500.0


def export_model(run, dataset: Dataset) -> Path:
    """The run's DCNN as a model file the pipeline loads (model_io format)."""
    path = run.directory / "dcnn.pt"
    if not path.is_file():
        module = run.classifier().module
        save_model(module, path, {
            "architecture": "DCNN", "window": run.result["window"], "channels": int(module.in_channels),
            "context": True, "fusion": Fusion(mode="two_channel").to_dict(),
            "joint_names": dataset.header["joint_names"], "protocol": dataset.protocol,
            "dataset": run.result.get("dataset"), "training": run.result.get("config"),
            "metrics": {"test": run.result.get("test")}, "command": command_line()})
    return path


def replay(model_path: Path, dataset: Dataset, episodes: list, config: PipelineConfig, settle_ms: float) -> dict:
    """Every episode through the pipeline; scored with and without settling time."""
    model = load_model(model_path)
    names = tuple(dataset.header["joint_names"])
    settled, unsettled = Scorer(settle_ms=settle_ms), Scorer(settle_ms=0.0)
    joint_ms = 0.0
    started = time.perf_counter()
    for n, record in enumerate(episodes):
        arrays = dataset.load(record)
        samples = arrays["label"].shape[0]
        stamps = (np.arange(samples, dtype=np.int64) + 1) * 1_000_000
        keys = [f"e{record.episode_id:04d}/{name}" for name in names]
        for j, key in enumerate(keys):
            for scorer in (settled, unsettled):
                scorer.add_truth_series(key, stamps, arrays["label"][:, j])
        pipeline = MonitorPipeline(model, config)
        for stamp, verdicts in feed_streams(pipeline, stamps, names, arrays["q_sensor"], arrays["tau_meas"],
                                            arrays["q_ref"], BLOCK, time.perf_counter_ns):
            for key, verdict in zip(keys, verdicts):
                settled.add_prediction(key, stamp, verdict.label)
                unsettled.add_prediction(key, stamp, verdict.label)
        joint_ms += len(names) * max(samples - model.window, 0)
        if (n + 1) % 20 == 0:
            print(f"    replayed {n + 1}/{len(episodes)} episodes ({time.perf_counter() - started:.0f} s)", flush=True)
    report, loose = settled.report(), unsettled.report()
    delays = np.array([e.delay_ms for e in report.events if e.detected], dtype=float)
    by_label = {}
    for code in [f.code for f in FAULTS]:
        events = [e for e in report.events if e.label == code]
        d = [e.delay_ms for e in events if e.detected]
        by_label[code] = {"events": len(events), "detected": len(d),
                          "median_delay_ms": float(np.median(d)) if d else None}
    healthy_alarms = sum(1 for fa in report.false_alarms
                         if fa.joint.split("/")[0] in {f"e{r.episode_id:04d}" for r in episodes if r.spec["label"] == "F10"})
    return {"episodes": len(episodes), "events": len(report.events), "detected": int(delays.size),
            "detection_rate": delays.size / len(report.events) if report.events else None,
            "median_delay_ms": float(np.median(delays)) if delays.size else None,
            "p95_delay_ms": float(np.percentile(delays, 95)) if delays.size else None,
            "max_delay_ms": float(delays.max()) if delays.size else None,
            "false_alarms": len(report.false_alarms), "false_alarms_in_healthy_episodes": healthy_alarms,
            "wrong_fault_changes_no_settling": len(loose.false_alarms),
            "joint_hours": joint_ms / 3.6e6, "settle_ms": settle_ms, "hop_accuracy": report.accuracy,
            "hops_scored": report.hops_scored, "by_label": by_label, "replay_s": time.perf_counter() - started,
            "pipeline": {"hop": config.hop, "debounce": config.debounce,
                         "confidence_threshold": config.confidence_threshold}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sweep_window", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--windows", type=int, nargs="+", default=list(WINDOWS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", type=Path, default=REPO / "data/generalization")
    parser.add_argument("--max-episodes", type=int, default=None, help="replay only the first N test episodes")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 epochs, 10 episodes, under data/")
    args = parser.parse_args(argv)
    quick_root = REPO / "data/bench_quick"
    settings = Settings(paper_data=REPO / "data/paper", generalization_data=args.data,
                        results=quick_root / "results" if args.quick else REPO / "results",
                        cache=quick_root / "cache" if args.quick else REPO / "data/bench_cache",
                        quick=args.quick, seed_protocols=("paper",))
    settings.results.mkdir(parents=True, exist_ok=True)
    max_episodes = 10 if args.quick and args.max_episodes is None else args.max_episodes
    dataset = Dataset(args.data)
    test_episodes = [r for r in dataset.records if r.split == "test"]
    if args.quick:  # the quick windows come from the first 100 episodes only
        test_episodes = [r for r in dataset.records[:100] if r.split == "test"]
    test_episodes = test_episodes[:max_episodes]
    config = PipelineConfig(joints=tuple(dataset.header["joint_names"]))
    windows = WindowCache(settings)
    started = time.perf_counter()
    rows, figures = [], []
    for n1 in sorted(args.windows):
        print(f"== N1 = {n1}", flush=True)
        run = train_run(settings, windows, "generalization", "DCNN", variant="c", window=n1, seed=args.seed)
        if run.result["status"] != "ok":
            rows.append({"N1": n1, "status": run.result["status"]})
            continue
        settle = max(DEFAULT_SETTLE_MS, n1 + config.debounce * config.hop)
        cache = run.directory / "replay.json"
        key = {"episodes": [r.episode_id for r in test_episodes], "settle_ms": settle, "hop": config.hop,
               "debounce": config.debounce, "confidence_threshold": config.confidence_threshold}
        cached = json.loads(cache.read_text()) if cache.is_file() else None
        if cached is None or cached.get("key") != key:
            print(f"  replaying {len(test_episodes)} test episodes through MonitorPipeline ...", flush=True)
            result = replay(export_model(run, dataset), dataset, test_episodes, config, settle)
            cached = {"key": key, "result": result}
            cache.write_text(json.dumps(cached, indent=1) + "\n")
        r = cached["result"]
        test = run.result["test"]
        timing = run.result.get("timing", {})
        fig = {"N1": n1, "seed": args.seed, "status": "ok", "window_accuracy": test["accuracy"],
               "window_balanced_accuracy": test["balanced_accuracy"], "episodes": r["episodes"],
               "fault_events": r["events"], "detected": r["detected"], "detection_rate": r["detection_rate"],
               "median_delay_ms": r["median_delay_ms"], "p95_delay_ms": r["p95_delay_ms"],
               "max_delay_ms": r["max_delay_ms"], "false_alarms": r["false_alarms"],
               "false_alarms_per_joint_hour": r["false_alarms"] / r["joint_hours"] if r["joint_hours"] else None,
               "false_alarms_in_healthy_episodes": r["false_alarms_in_healthy_episodes"],
               "wrong_fault_changes_no_settling": r["wrong_fault_changes_no_settling"],
               "settle_ms": r["settle_ms"], "hop_accuracy": r["hop_accuracy"],
               "infer_batch6_ms": timing.get("batch6_ms"), "train_s": run.result["train_s"],
               "epochs_run": run.result["fit"]["epochs_run"], "replay_s": r["replay_s"]}
        fig |= {f"detected_{c}": f"{v['detected']}/{v['events']}" for c, v in r["by_label"].items()}
        fig |= {f"median_delay_{c}_ms": v["median_delay_ms"] for c, v in r["by_label"].items()}
        rows.append(fig)
        figures.append((n1, r, run))
    write_csv(settings.results / "window_sweep.csv", rows)
    write_report(settings, rows, figures, config, test_episodes, time.perf_counter() - started)
    plot(rows, settings.results / "window_sweep.png")
    return 0


def write_report(settings: Settings, rows: list[dict], figures: list, config: PipelineConfig, episodes: list,
                 seconds: float) -> None:
    ok = [r for r in rows if r.get("status") == "ok"]
    notes = [f"DCNN, input (c) two_channel + context, generalization dataset (split by episode), training seed "
             f"{ok[0]['seed'] if ok else '–'}, hop 64, TrainConfig defaults (threads 1). Online: "
             f"{len(episodes)} test episodes replayed through MonitorPipeline (hop {config.hop}, debounce "
             f"{config.debounce}, confidence {config.confidence_threshold}); scoring.Scorer. A detection is the first "
             "hop whose debounced label equals the true fault; its delay is counted from the fault's onset, so it "
             "includes filling the window with faulty samples, the debounce and the hop. Delays: over detected "
             "events. False alarms: changes of the debounced label to a fault the truth does not have, outside the "
             "settling time; 'no settling' counts every such change. Window accuracy: the test split's windows "
             "(hop 64, all joints), offline.", "", f"{machine()}."]
    lines = markdown_header("Window length N1 against detection delay (measured)", settings, seconds, notes)
    lines += ["| N1 | window accuracy % | window balanced % | fault events | detection rate % | median delay ms | "
              "p95 delay ms | false alarms (settle) | per joint-hour | in healthy episodes | wrong-fault changes, "
              "no settling | hop accuracy % | infer ms / 6 windows | train s |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in ok:
        lines.append(f"| {r['N1']} | {pct(r['window_accuracy'])} | {pct(r['window_balanced_accuracy'])} | "
                     f"{r['fault_events']} | {pct(r['detection_rate'], 1)} | {_ms(r['median_delay_ms'])} | "
                     f"{_ms(r['p95_delay_ms'])} | {r['false_alarms']} ({r['settle_ms']:.0f} ms) | "
                     f"{r['false_alarms_per_joint_hour']:.1f} | {r['false_alarms_in_healthy_episodes']} | "
                     f"{r['wrong_fault_changes_no_settling']} | {pct(r['hop_accuracy'], 1)} | "
                     f"{r['infer_batch6_ms']:.2f} | {r['train_s']:.0f} |")
    for r in rows:
        if r.get("status") != "ok":
            lines.append(f"| {r['N1']} | {r['status']} |" + " |" * 12)
    lines += ["", "Detected events / events, and median delay ms, per fault:", "",
              "| N1 | " + " | ".join(f.code for f in FAULTS) + " |", "|---" * (len(FAULTS) + 1) + "|"]
    for n1, r, _ in figures:
        cells = []
        for f in FAULTS:
            v = r["by_label"][f.code]
            delay = f", {v['median_delay_ms']:.0f}" if v["median_delay_ms"] is not None else ""
            cells.append(f"{v['detected']}/{v['events']}{delay}")
        lines.append(f"| {n1} | " + " | ".join(cells) + " |")
    lines += ["", "Window recall % per class (offline, test split):", "",
              "| N1 | " + " | ".join(CODES) + " |", "|---" * (len(CODES) + 1) + "|"]
    for n1, _, run in figures:
        per_class = run.result["test"]["per_class"]
        lines.append(f"| {n1} | " + " | ".join(pct(per_class[c]["recall"], 1) for c in CODES) + " |")
    write_markdown(settings.results / "window_sweep.md", lines)


def _ms(x: float | None) -> str:
    return "–" if x is None else f"{x:.0f}"


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return
    n1 = [r["N1"] for r in ok]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.plot(n1, [100 * r["window_balanced_accuracy"] for r in ok], "o-", label="window balanced accuracy (offline)")
    a.plot(n1, [100 * r["detection_rate"] for r in ok], "s-", label="detection rate (online)")
    a.plot(n1, [100 * r["hop_accuracy"] for r in ok], "^-", label="hop accuracy of the debounced label")
    a.set_ylabel("%")
    b.plot(n1, [r["median_delay_ms"] for r in ok], "o-", label="median detection delay")
    b.plot(n1, [r["p95_delay_ms"] for r in ok], "s--", label="p95 detection delay")
    b.plot(n1, n1, ":", color="grey", label="N1 (window fill)")
    b.set_ylabel("ms from fault onset")
    for r in ok:
        b.annotate(f"{r['false_alarms']} FA", (r["N1"], r["p95_delay_ms"] or 0), textcoords="offset points",
                   xytext=(4, 4), fontsize=7)
    for ax in (a, b):
        ax.set_xscale("log", base=2)
        ax.set_xticks(n1, [str(x) for x in n1])
        ax.set_xlabel("window N1 (samples = ms)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("DCNN (c) on the generalization test episodes, replayed through MonitorPipeline "
                 "(hop 50, debounce 3)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
