"""Replay and bag-writing benchmarks.

1. Bag writing from the simulator (generate_bags' writer): x real time per core, for the
   bag writing alone and end to end (simulation + writing).
2. Offline replay of one bag (seconds of 1 kHz, 6-joint data per wall second), all with
   the same torch threads: (a) the pipeline alone: the bag's messages already in memory,
   fed one by one to a fresh MonitorPipeline (the network's cost per hop bounds it: one
   forward pass per hop, as online); (b) `replay` report only (bag reading, profiling,
   scoring on top); (c) `replay` writing the output bag too. replay's own overhead per
   message is (b) - (a), and (c) - (b) is the output writer's.
3. Fleet replay of 8 bags: 1 and 2 workers (Ray, local), end to end (replay's own fleet
   path: ray.init and the workers' imports included) and on warm workers (already holding
   the model, as on a long-lived cluster), with the per-bag replay time summed; the ratios
   are computed from the runs of this one invocation. Also what Ray costs: `import ray` and
   ray.init in a fresh process. The load average is recorded before and after (the
   machine is shared: a loaded machine cannot give 2 workers 2 cores).

    .venv/bin/python bench/bench_replay.py [--seconds 60] [--threads 1] [--repeat 3] [--fleet-seconds 24]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import print_table, write_results

from fault_monitor.bag import read_bag
from fault_monitor.generate_bags import load_scenario, scenario_files, write_scenario_bag
from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.replay import ReplayOptions, replay_offline
from fault_monitor.replay.fleet import FleetJob, run_fleet, run_on_ray, start_ray
from fault_monitor.replay.metadata import resolve_payload
from fault_monitor.replay.session import robot_for, set_threads

STREAM = {"/joint_states": "joint_states", "/joint_commands": "joint_commands"}


def scenario(name: str, seconds: float):
    s = load_scenario(next(p for p in scenario_files() if p.stem == name))
    return dataclasses.replace(s, duration_s=max(s.duration_s, seconds))


def pipeline_alone(bag: Path, model, threads: int) -> tuple[float, int]:
    """(wall s, messages) of the bag's JointStates fed one by one to a fresh pipeline, from memory."""
    messages = [m for m in read_bag(bag)[0] if m.topic in STREAM]
    set_threads(threads)
    robot = robot_for(model, tuple(model.joint_names), resolve_payload(None, bag, model.spec.kind == "residual"))
    pipeline = MonitorPipeline(model, PipelineConfig(joints=tuple(model.joint_names), threads=threads), robot)
    start = time.perf_counter()
    for m in messages:
        pipeline.add(STREAM[m.topic], m.data, time.perf_counter_ns())
    pipeline.flush()
    return time.perf_counter() - start, len(messages)


def ray_costs() -> tuple[float, float]:
    """(import ray s, ray.init s) in a fresh process."""
    code = ("import time; t = time.perf_counter(); import ray; a = time.perf_counter() - t; t = time.perf_counter(); "
            "ray.init(num_cpus=1, include_dashboard=False, logging_level='ERROR'); b = time.perf_counter() - t; "
            "ray.shutdown(); print(a, b)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300).stdout.split()
    return float(out[-2]), float(out[-1])


def fleet_jobs(bags: list[Path], out: Path) -> list[FleetJob]:
    options = ReplayOptions(timeline=False)
    return [FleetJob(str(b), str(out / f"{b.stem}.replay.mcap"), False, None, options) for b in bags]


def checked(summaries: list[dict]) -> float:
    """Per-bag replay seconds summed (every bag must have replayed)."""
    failed = [s for s in summaries if not s["ok"]]
    if failed:
        raise SystemExit(f"fleet bench: {failed[0]['bag']}: {failed[0]['error']}")
    return sum(s["wall_s"] for s in summaries)


def fleet_cold(bags: list[Path], out: Path, workers: int) -> tuple[float, float]:
    """(wall s, per-bag s summed) of `replay`'s fleet path end to end: ray.init, worker start-up, imports."""
    start = time.perf_counter()
    summaries, backend = run_fleet(fleet_jobs(bags, out), workers, None, True, lambda s: None, print)
    if not backend.startswith("Ray"):
        raise SystemExit(f"fleet bench: Ray did not run ({backend})")
    return time.perf_counter() - start, checked(summaries)


def fleet_warm(bags: list[Path], warmup: Path, out: Path, workers: int) -> tuple[float, float]:
    """(wall s, per-bag s summed) on Ray workers that already hold the model (a long-lived cluster's case)."""
    ray, backend = start_ray(workers, None)
    if ray is None:
        raise SystemExit(f"fleet bench: {backend}")
    try:
        run_on_ray(ray, fleet_jobs([warmup] * workers, out), lambda s: None)   # every worker imports and loads
        start = time.perf_counter()
        work = checked(run_on_ray(ray, fleet_jobs(bags, out), lambda s: None))
        return time.perf_counter() - start, work
    finally:
        ray.shutdown()


def single_bag_rows(bag: Path, model, seconds: float, threads: int, tmp: Path, repeat: int) -> list[dict]:
    """Measure the three single-bag figures, each the best of `repeat` interleaved rounds.

    The best, because a shared machine's other load only ever slows a run down.
    """
    options = ReplayOptions(threads=threads, timeline=False)
    labels = ("pipeline alone", "replay, report only", "replay, writing the output bag")
    best = dict.fromkeys(labels, float("inf"))
    messages = 0
    for _ in range(repeat):
        wall, messages = pipeline_alone(bag, model, threads)
        best[labels[0]] = min(best[labels[0]], wall)
        for label, out in zip(labels[1:], (None, tmp / "o.mcap")):
            best[label] = min(best[label], replay_offline(bag, model, options, out)[0].wall_s)
    rows = []
    for label in labels:
        speed = seconds / best[label]
        what = " (messages from memory)" if label == labels[0] else ""
        rows.append({"figure": f"{label}{what}, {threads} torch thread(s), best of {repeat}", "value": f"{speed:.1f}",
                     "unit": f"x real time (an hour in {3600 / speed:.0f} s)"})
    rows.append({"figure": "replay's own cost per JointState (reading, profiling, scoring)",
                 "value": f"{(best[labels[1]] - best[labels[0]]) / messages * 1e6:.1f}",
                 "unit": "us per message (report only - pipeline alone)"})
    rows.append({"figure": "the output bag's cost per JointState (input copied, /fault_label, /diagnostics)",
                 "value": f"{(best[labels[2]] - best[labels[1]]) / messages * 1e6:.1f}",
                 "unit": "us per message (with output bag - report only)"})
    return rows


def fleet_rows(tmp: Path, fleet_seconds: float) -> list[dict]:
    names = ["faults_a", "faults_b", "healthy_soak", "faults_a"] * 2
    bags = [write_scenario_bag(scenario(name, fleet_seconds), tmp / f"fleet{i}.mcap", duration_s=fleet_seconds).path
            for i, name in enumerate(names)]
    warmup = write_scenario_bag(scenario("healthy_soak", 2.0), tmp / "warmup.mcap", duration_s=2.0).path
    load_before = os.getloadavg()[0]
    runs = {(kind, w): (fleet_cold(bags, tmp, w) if kind == "end to end" else fleet_warm(bags, warmup, tmp, w))
            for kind in ("end to end", "warm workers") for w in (1, 2)}
    load_after = os.getloadavg()[0]
    import_s, init_s = ray_costs()
    data = fleet_seconds * len(bags)
    rows = []
    for (kind, w), (wall, work) in runs.items():
        rows.append({"figure": f"fleet of {len(bags)} bags ({fleet_seconds:g} s each), {w} worker(s), {kind}",
                     "value": f"{wall:.1f}", "unit": f"s ({data / wall:.1f}x real time; per-bag replay summed "
                                                     f"{work:.1f} s)"})
    for kind in ("end to end", "warm workers"):
        rows.append({"figure": f"fleet speed-up, 2 workers / 1 worker ({kind}, this run)",
                     "value": f"{runs[(kind, 1)][0] / runs[(kind, 2)][0]:.2f}",
                     "unit": f"x (goal >= 1.8; load average {load_before:.1f} before, {load_after:.1f} after, "
                             f"{os.cpu_count()} CPUs)"})
    rows.append({"figure": "import ray / ray.init (local, fresh process)", "value": f"{import_s:.1f} / {init_s:.1f}",
                 "unit": "s (paid by fleet runs only)"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the single-bag benchmark bag")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the single-bag replays")
    parser.add_argument("--fleet-seconds", type=float, default=24.0, help="length of each of the 8 fleet bags")
    parser.add_argument("--repeat", type=int, default=3, help="rounds of the single-bag figures (best is kept)")
    args = parser.parse_args()
    model = load_model()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        stats = write_scenario_bag(scenario("faults_a", args.seconds), tmp / "bench.mcap", duration_s=args.seconds)
        rows.append({"figure": "bag writing from the simulator (writing only)", "value": f"{stats.bag_realtime:.1f}",
                     "unit": "x real time per core (goal >= 20)"})
        rows.append({"figure": "generate_bags end to end (simulation + writing)", "value": f"{stats.realtime:.1f}",
                     "unit": "x real time per core"})
        rows += single_bag_rows(stats.path, model, args.seconds, args.threads, tmp, args.repeat)
        rows += fleet_rows(tmp, args.fleet_seconds)
    print_table(rows)
    write_results("bench_replay", rows, {"seconds": args.seconds, "threads": args.threads, "repeat": args.repeat,
                                         "fleet_seconds": args.fleet_seconds, "model": model.model_id})


if __name__ == "__main__":
    main()
