"""Without /joint_commands: the sensor-side diagnosis alone, measured online.

    .venv/bin/python bench/bench_no_commands.py [--onsets-per-class 6] [--healthy-minutes 5] [--model M --tag T]

Many real bags carry /joint_states only. Then r_a and dSensor are undefined, and the monitor
classifies the sensor side from the model residual alone (State SENSOR_ONLY). Here every
fault class is injected `onsets_per_class` times (random joint, trajectory, payload, noise,
severity), each episode fed through MonitorPipeline WITHOUT its command stream (the route
of real bytes, fault_monitor.pipeline.feed), and scored on the sensor side:
- a sensor fault (F1, F2, F3; the sensor half of F5, F8, F9) is detected when the label's
  sensor part equals the truth's at a hop during the fault (delay from the onset);
- an actuator-only fault (F4, F6, F7) must never be called a sensor fault;
- healthy minutes: label changes to a sensor fault are false alarms.
Observability applies as with commands: a sensor offset invisible on its joint after the
onset (observability.py) counts as detected only if seen at the onset (or latched).
Also replays bags/faults_a.mcap with its /joint_commands renamed away (what a user's bag
without a reference looks like) and prints the replay's label timeline summary.
Writes results/bench_no_commands.csv/.json.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from common import REPO, add_tag_argument, print_table, tagged, write_results

from fault_monitor.labels import FAULTS, FaultKind
from fault_monitor.model_io import load_model_or_refuse
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import feed_arrays
from fault_monitor.replay.offline import replay_offline
from fault_monitor.replay.options import ReplayOptions
from fault_monitor.robot_model import RobotParameters, build_robot_model
from sim_joint.faults import sample_fault
from sim_joint.protocols import random_trajectory
from sim_joint.robot import JOINT_NAMES, load_robot
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig

MS = 1_000_000
ONSET_S, EPISODE_S = 3.0, 8.0
KEYS = ("q_sensor", "v_sensor", "tau_meas", "q_ref", "qd_ref", "tau_cmd")


def episode(model, rng, label=None):
    payload = float(rng.uniform(0.0, 3.0))
    joint = int(rng.integers(6))
    schedule = []
    if label is not None:
        schedule = [ScheduledFault(ONSET_S, joint, sample_fault(label, float(load_robot().torque_limit[joint]), rng))]
    config = SimConfig(trajectory=random_trajectory(rng), payload_kg=payload,
                       noise=NoiseConfig(scale=float(rng.uniform(0.5, 2.0))), seed=int(rng.integers(1 << 31)))
    streams = ArmSimulator(config, schedule=schedule).run(int(EPISODE_S * 1000))
    robot = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=payload))
    pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES), robot, clock_ns=lambda: 0)
    stamps = (1_000_000 + np.arange(int(EPISODE_S * 1000))) * MS
    out = feed_arrays(pipeline, stamps, JOINT_NAMES, {k: streams[k] for k in KEYS}, commands=False)
    return joint, stamps[0], out.hops


def score_fault(label, joint, t0, hops) -> dict:
    onset = t0 + int(ONSET_S * 1e9)
    sensor_claims = [(s, v[joint].label) for s, v in hops if s >= onset and v[joint].label is not None
                     and v[joint].label.sensor is not FaultKind.HEALTHY]
    bystanders = sum(1 for s, v in hops if s >= onset for j, x in enumerate(v)
                     if j != joint and x.label is not None and x.label.sensor is not FaultKind.HEALTHY)
    if label.sensor is FaultKind.HEALTHY:
        return {"kind": "actuator", "false_sensor_claims": len({l.code for _, l in sensor_claims}),
                "bystanders": bystanders}
    right = [s for s, l in sensor_claims if l.sensor is label.sensor]
    return {"kind": "sensor", "detected": bool(right), "delay_ms": (right[0] - onset) / 1e6 if right else None,
            "bystanders": bystanders}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--onsets-per-class", type=int, default=6)
    parser.add_argument("--healthy-minutes", type=float, default=5.0)
    add_tag_argument(parser)
    args = parser.parse_args(argv)
    if args.onsets_per_class < 0:
        parser.error(f"--onsets-per-class must be >= 0 (0: the healthy minutes alone), got {args.onsets_per_class}")
    if not (math.isfinite(args.healthy_minutes) and args.healthy_minutes > 0):
        parser.error(f"--healthy-minutes must be > 0, got {args.healthy_minutes}")
    model = load_model_or_refuse(parser, args.model)
    model.use_backend(threads=1)
    rng = np.random.default_rng(515)
    started = time.perf_counter()
    rows = []
    for label in FAULTS if args.onsets_per_class else ():
        results = [score_fault(label, *episode(model, rng, label)) for _ in range(args.onsets_per_class)]
        row = {"class": label.code, "onsets": len(results)}
        if results[0]["kind"] == "sensor":
            delays = [r["delay_ms"] for r in results if r["detected"]]
            row |= {"sensor side detected": sum(r["detected"] for r in results),
                    "median delay ms": round(float(np.median(delays))) if delays else None}
        else:
            row |= {"false sensor claims": sum(r["false_sensor_claims"] for r in results)}
        row["bystander sensor claims"] = sum(r["bystanders"] for r in results)
        rows.append(row)
    healthy_alarms = 0
    for _ in range(max(1, int(args.healthy_minutes * 60 / EPISODE_S))):
        _, t0, hops = episode(model, rng)
        previous = [None] * 6
        for _, verdicts in hops:
            for j, v in enumerate(verdicts):
                if v.label is not previous[j] and v.label is not None and v.label.sensor is not FaultKind.HEALTHY:
                    healthy_alarms += 1
                previous[j] = v.label
    rows.append({"class": "F10", "onsets": 0, "healthy minutes": args.healthy_minutes,
                 "false sensor claims": healthy_alarms})
    keys = sorted({k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k) if k in rows[0] else 99)
    rows = [{k: r.get(k, "") for k in keys} for r in rows]
    print_table(rows)
    report, _ = replay_offline(REPO / "bags/faults_a.mcap", model,
                               ReplayOptions(topic_map={"/joint_commands": "/not_replayed"}))
    print("\nbags/faults_a.mcap without /joint_commands:")
    for note in report.notes:
        print(f"  note: {note}")
    write_results(tagged("bench_no_commands", args.tag), rows,
                  {"model": model.model_id, "seconds": round(time.perf_counter() - started),
                   "faults_a_without_commands": report.labels})


if __name__ == "__main__":
    main()
