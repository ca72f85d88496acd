"""Model mismatch: how the shipped model does when the arm is not its URDF.

    .venv/bin/python bench/bench_mismatch.py [--levels 0 0.05 0.1 0.2] [--episodes 60] [--healthy-minutes 10]
                                             [--model M --tag T]

For each mismatch level m (sim_joint/mismatch.py: link masses, centres of mass and
inertias, friction, reflected inertia and the payload of the PLANT off by up to m, the
controller and the monitor on the nominal model with the payload estimate):
1. a fresh generalization dataset (seed 3100 + the level in per mille, `generate_dataset
   --mismatch-fixed m`: 3150 at 5 %, whatever other levels are asked for) scored window by
   window as `evaluate` does: balanced, observable balanced, set accuracy and mean set size,
   per-class recall;
2. `healthy_minutes` of a healthy arm at that mismatch (random trajectories, payloads and
   noise; 1 min episodes, each arm identified first from its own healthy commissioning run,
   sim_joint/calibration_run.py, as a user runs `calibrate`) replayed through MonitorPipeline
   as the monitor runs: label changes to a fault are false alarms, per joint-hour and per
   joint; and the same minutes with the nominal URDF (no calibration), for comparison (the
   minutes' seed: 4100 + the level in per mille).
Writes results/bench_mismatch.csv/.json (the JSON's meta lists each false alarm: minute, payload,
joint, label, time and length) and prints the tolerance: the largest level up to which no level
raised a healthy false alarm.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from common import add_tag_argument, print_table, tagged, write_results

from fault_monitor.evaluate import evaluate
from fault_monitor.labels import CODES
from fault_monitor.model_io import load_model_or_refuse
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import feed_arrays
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.identification import calibrated
from sim_joint.calibration_run import calibrate_episode
from sim_joint.faults import HEALTHY_JOINT
from sim_joint.generate_dataset import generate
from sim_joint.integrator import DEFAULT_INTEGRATOR
from sim_joint.protocols import EpisodeSpec, random_trajectory
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator

MS = 1_000_000
EPISODE_S = 60.0
KEYS = ("q_sensor", "v_sensor", "tau_meas", "q_ref", "qd_ref", "tau_cmd")


def window_scores(model, level: float, episodes: int, seed: int, root: Path) -> dict:
    data = root / f"mismatch_{level:g}"
    generate("generalization", data, seed, episodes, progress=False, mismatch_fixed=level,
             torque_lead=model.spec.residual.torque_lead)   # identified as the model pairs torque and state
    summary, _, _ = evaluate(model, data, "all", 64)
    seen = summary.get("observability", {})
    return {"balanced_pct": round(100 * summary["balanced_accuracy"], 2),
            "observable_balanced_pct": round(100 * (seen.get("observable_balanced_accuracy") or 0.0), 2),
            "set_accuracy_pct": round(100 * (seen.get("set_accuracy") or 0.0), 2),
            "mean_set_size": seen.get("mean_set_size"),
            "recall_pct": {c: (None if m["recall"] is None else round(100 * m["recall"], 1))
                           for c, m in summary["per_class"].items()}}


def healthy_spec(rng: np.random.Generator, level: float, episode: int) -> EpisodeSpec:
    """Return a healthy minute's episode on a plant `level` away from the model (its own mismatch seed)."""
    return EpisodeSpec(episode_id=episode, protocol="generalization", seed=int(rng.integers(1 << 31)),
                       duration_s=EPISODE_S, trajectory=random_trajectory(rng), payload_kg=float(rng.uniform(0, 3)),
                       noise_scale=float(rng.uniform(0.5, 2.0)), label="F10", fault_joint=-1, fault=HEALTHY_JOINT,
                       onset_s=0.0, window_joints=tuple(range(6)), split="test", mismatch=level)


def healthy_alarms(model, level: float, minutes: float, seed: int, calibrate: bool = True) -> dict:
    """Count label changes to a fault on healthy arms.

    Each arm is identified from its own commissioning run first (as dataset episodes are), unless `calibrate`
    is False (the nominal URDF).
    """
    rng = np.random.default_rng(seed)
    alarms_by_joint = dict.fromkeys(JOINT_NAMES, 0)
    alarms: list[dict] = []
    seconds = 0.0
    for e in range(max(1, int(round(minutes * 60 / EPISODE_S)))):
        spec = healthy_spec(rng, level, e)
        streams = ArmSimulator(spec.sim_config()).run(spec.num_samples)
        robot = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=spec.payload_kg))
        if calibrate:
            robot = calibrated(robot, calibrate_episode(spec, DEFAULT_INTEGRATOR, model.spec.residual.torque_lead))
        pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES), robot, clock_ns=lambda: 0)
        stamps = (10_000 + e * 100_000 + np.arange(int(EPISODE_S * 1000))) * MS
        out = feed_arrays(pipeline, stamps, JOINT_NAMES, {k: streams[k] for k in KEYS})
        for run in alarm_runs(out.hops, e, int(stamps[0])):
            alarms_by_joint[run["joint"]] += 1
            alarms.append(run | {"payload_kg": round(spec.payload_kg, 2)})
        seconds += EPISODE_S
    joint_hours = seconds * len(JOINT_NAMES) / 3600.0
    return {"healthy_minutes": round(seconds / 60, 1), "healthy_false_alarms": sum(alarms_by_joint.values()),
            "false_alarms_per_joint_hour": round(sum(alarms_by_joint.values()) / joint_hours, 2),
            "false_alarms_by_joint": alarms_by_joint, "alarms": alarms}


def alarm_runs(hops: list, minute: int, origin_ns: int) -> list[dict]:
    """Each run of one fault label on a joint of a healthy arm: a false alarm, where and how long.

    A run begins at every change of a joint's label to a fault label (F2 then F1 is two alarms) and
    lasts while that label does; `at_s` is its first hop after `origin_ns`, `hops` its length.
    """
    runs: list[dict] = []
    current: dict[str, dict] = {}
    for stamp, verdicts in hops:
        for v in verdicts:
            code = v.label.code if v.label is not None and v.label.is_fault else None
            run = current.get(v.joint)
            if run is not None and run["label"] != code:
                runs.append(current.pop(v.joint))
            if code is not None:
                current.setdefault(v.joint, {"minute": minute, "joint": v.joint, "label": code,
                                             "at_s": round((stamp - origin_ns) / 1e9, 3), "hops": 0})["hops"] += 1
    return sorted(runs + list(current.values()), key=lambda r: (r["at_s"], r["joint"]))


def tolerance_pct(rows: list[dict]) -> float | None:
    """Return the largest level up to which no level raised a healthy false alarm (None if the lowest did).

    A level with no alarm above one with an alarm is luck of that level's ten minutes, not tolerance.
    """
    tolerance = None
    for row in sorted(rows, key=lambda r: r["mismatch_pct"]):
        if row["healthy_false_alarms"]:
            break
        tolerance = row["mismatch_pct"]
    return tolerance


def level_seed(base: int, level: float) -> int:
    """Return a level's seed: its own value decides the draw, not its place in --levels."""
    return base + round(1000 * level)


def levels_problem(levels: list[float]) -> str | None:
    """Return why --levels cannot be benched (None when they can): each in [0, 1), no level twice."""
    if not all(math.isfinite(x) and 0.0 <= x < 1.0 for x in levels):
        return f"--levels must lie in [0, 1) (a fraction: 0.1 is 10 %), got {levels}"
    if len({level_seed(0, x) for x in levels}) != len(levels):
        return f"--levels names a level twice (to the per mille), got {levels}"
    return None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--levels", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2])
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--healthy-minutes", type=float, default=10.0)
    add_tag_argument(parser)
    args = parser.parse_args(argv)
    problem = levels_problem(args.levels)
    if problem:
        parser.error(problem)
    if args.episodes < 1 or not (math.isfinite(args.healthy_minutes) and args.healthy_minutes > 0):
        parser.error(f"--episodes must be >= 1 and --healthy-minutes > 0, got {args.episodes}, {args.healthy_minutes}")
    model = load_model_or_refuse(parser, args.model)
    model.use_backend(threads=1)
    rows, started = [], time.perf_counter()
    examples: dict[str, dict] = {}   # each level's false alarms (all identified, the first 20 with the URDF alone)
    with tempfile.TemporaryDirectory() as tmp:
        for level in args.levels:
            scores = window_scores(model, level, args.episodes, level_seed(3100, level), Path(tmp))
            alarms = healthy_alarms(model, level, args.healthy_minutes, level_seed(4100, level))
            uncalibrated = healthy_alarms(model, level, args.healthy_minutes, level_seed(4100, level), calibrate=False)
            examples[f"{100 * level:g} %"] = {"identified": alarms["alarms"], "urdf_alone": uncalibrated["alarms"][:20]}
            rows.append({"mismatch_pct": round(100 * level, 1),
                         **{k: v for k, v in scores.items() if k != "recall_pct"},
                         **{k: v for k, v in alarms.items() if k not in ("false_alarms_by_joint", "alarms")},
                         "uncalibrated_false_alarms_per_joint_hour": uncalibrated["false_alarms_per_joint_hour"],
                         **{f"recall_{c}": scores["recall_pct"][c] for c in CODES},
                         **{f"alarms_{j}": n for j, n in alarms["false_alarms_by_joint"].items()}})
            print_table([{k: rows[-1][k] for k in list(rows[-1])[:9]}])
            for run in alarms["alarms"]:
                print(f"  false alarm, arm identified: minute {run['minute']} ({run['payload_kg']} kg), {run['joint']} "
                      f"{run['label']} at {run['at_s']} s for {run['hops']} hops")
    tolerance = tolerance_pct(rows)
    print_table([{k: r[k] for k in list(r)[:9]} for r in rows])
    print(f"mismatch tolerance (no healthy false alarm at this level or any below): {tolerance} %")
    write_results(tagged("bench_mismatch", args.tag), rows,
                  {"model": model.model_id, "episodes_per_level": args.episodes, "tolerance_pct": tolerance,
                   "seconds": round(time.perf_counter() - started), "false_alarms": examples})


if __name__ == "__main__":
    main()
