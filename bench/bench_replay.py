"""Replay and bag-writing benchmarks (issue 5).

1. Bag writing from the simulator (generate_bags' writer): x real time per core, for the
   bag writing alone and end to end (simulation + writing).
2. Offline replay of the classifier pipeline: seconds of 1 kHz, 6-joint data per wall
   second, (a) the pipeline alone on in-memory streams, (b) `replay` end to end on a bag
   (read + decode + pipeline, report only), (c) `replay` writing the output bag too.
   The issue's target: >= 200x (an hour in <= 18 s).

    .venv/bin/python bench/bench_replay.py [--seconds 60] [--threads 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from common import print_table, write_results

from fault_monitor.generate_bags import load_scenario, scenario_files, write_scenario_bag
from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig, feed_streams
from fault_monitor.replay import replay_offline
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

MS = 1_000_000


def pipeline_alone(model, seconds: float, threads: int) -> float:
    streams = ArmSimulator(SimConfig(seed=5)).run(int(seconds * 1000))
    pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES, threads=threads))
    stamps = 10**18 + np.arange(streams.n, dtype=np.int64) * MS
    start = time.perf_counter()
    feed_streams(pipeline, stamps, JOINT_NAMES, streams["q_sensor"], streams["tau_meas"], streams["q_ref"])
    return seconds / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the benchmark bag")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="torch threads for replay")
    args = parser.parse_args()
    model = load_model()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench.mcap"
        scenario = load_scenario(next(p for p in scenario_files() if p.stem == "faults_a"))
        scenario = dataclasses.replace(scenario, duration_s=max(scenario.duration_s, args.seconds))
        stats = write_scenario_bag(scenario, bag, duration_s=args.seconds)
        rows.append({"figure": "bag writing from the simulator (writing only)", "value": f"{stats.bag_realtime:.1f}",
                     "unit": "x real time per core (goal >= 20)"})
        rows.append({"figure": "generate_bags end to end (simulation + writing)", "value": f"{stats.realtime:.1f}",
                     "unit": "x real time per core"})
        for threads in sorted({1, args.threads}):
            speed = pipeline_alone(model, args.seconds, threads)
            rows.append({"figure": f"pipeline alone, {threads} torch thread(s)", "value": f"{speed:.0f}",
                         "unit": f"x real time (an hour in {3600 / speed:.0f} s; goal >= 200)"})
        config = PipelineConfig(joints=JOINT_NAMES, threads=args.threads)
        for label, out in (("replay, report only", None), ("replay, writing the output bag", Path(tmp) / "o.mcap")):
            report, _ = replay_offline(bag, out, model, config, {}, {}, timeline=False)
            rows.append({"figure": f"{label} ({args.threads} threads)", "value": f"{report.speed:.0f}",
                         "unit": f"x real time (an hour in {3600 / report.speed:.0f} s; goal >= 200)"})
    print_table(rows)
    write_results("bench_replay", rows, {"seconds": args.seconds, "threads": args.threads, "model": model.model_id})


if __name__ == "__main__":
    main()
