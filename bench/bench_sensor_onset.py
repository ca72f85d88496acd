"""The sensor fit through a sensor fault's onset: whether an offset reads as an offset, a gain as a gain.

    .venv/bin/python bench/bench_sensor_onset.py [--episodes-per-case 3] [--restart-deg 0.1] [--seed 0]

For every sensor gain or offset class (F1, F2, F8, F9) on every joint whose angle enters the
dynamics (upperArm, foreArm, wrist1, wrist2), `episodes_per_case` random episodes (trajectory,
payload, noise, severity), each through the residual front end twice: an estimator that fits
through the onset (the previous release's) and one that forgets its past at a position step
above `restart_deg` (sensor_estimator.py, `restart_jump`; the shipped one at 0.1). Per episode
and span after the onset, the mean z-scores of the faulty joint's offset and gain estimates; the
fault READS AS ITS KIND when the z-score of its own kind is the larger in magnitude. Spans:
0.1–0.6 s after the onset (what the first windows see) and 2–3 s (the fit settled). Writes
results/bench_sensor_onset.csv/.json.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from common import print_table, write_results

from fault_monitor.labels import FaultKind, get_label
from fault_monitor.residuals import ResidualConfig, ResidualFilter
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.sensor_estimator import EstimatorConfig
from sim_joint.faults import sample_fault
from sim_joint.protocols import random_trajectory
from sim_joint.robot import JOINT_NAMES, load_robot
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig

ONSET = 1500                                    # samples
SPANS = {"0.1-0.6 s": (100, 600), "2-3 s": (2000, 3000)}
CLASSES = ("F1", "F2", "F8", "F9")
JOINTS = (1, 2, 3, 4)


def z_scores(robot, streams, config: ResidualConfig, joint: int) -> dict[str, tuple[float, float]]:
    block = ResidualFilter(robot, config).process(streams["q_sensor"], streams["v_sensor"], streams["tau_meas"])
    offset_z = block.offset[:, joint] / block.offset_std[:, joint]
    gain_z = block.gain[:, joint] / block.gain_std[:, joint]
    return {name: (float(offset_z[ONSET + a: ONSET + b].mean()), float(gain_z[ONSET + a: ONSET + b].mean()))
            for name, (a, b) in SPANS.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes-per-case", type=int, default=3)
    parser.add_argument("--restart-deg", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    limits = load_robot().torque_limit
    estimators = {"fit through the onset": ResidualConfig(),
                  f"restart at a step > {args.restart_deg:g} deg": ResidualConfig(
                      estimator=EstimatorConfig(restart_jump=math.radians(args.restart_deg)))}
    rows = []
    started = time.perf_counter()
    for code in CLASSES:
        label = get_label(code)
        for joint in JOINTS:
            for _ in range(args.episodes_per_case):
                payload = float(rng.uniform(0.0, 3.0))
                fault = sample_fault(label, float(limits[joint]), rng)
                config = SimConfig(trajectory=random_trajectory(rng), payload_kg=payload,
                                   noise=NoiseConfig(scale=float(rng.uniform(0.5, 2.0))),
                                   seed=int(rng.integers(1 << 31)))
                streams = ArmSimulator(config, schedule=[ScheduledFault(ONSET / 1000, joint, fault)]).run(
                    ONSET + 3000)
                robot = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=payload))
                for estimator, residual in estimators.items():
                    for span, (oz, gz) in z_scores(robot, streams, residual, joint).items():
                        own = abs(oz) > abs(gz) if label.sensor is FaultKind.OFFSET else abs(gz) > abs(oz)
                        rows.append({"class": code, "joint": JOINT_NAMES[joint], "estimator": estimator,
                                     "span": span, "offset_z": round(oz, 2), "gain_z": round(gz, 2),
                                     "reads_as_its_kind": bool(own)})
    table = []
    for estimator in estimators:
        for span in SPANS:
            row = {"estimator": estimator, "span after onset": span}
            for code in CLASSES:
                sel = [r["reads_as_its_kind"] for r in rows
                       if r["estimator"] == estimator and r["span"] == span and r["class"] == code]
                row[code] = f"{sum(sel)}/{len(sel)}"
            table.append(row)
    print("episodes whose faulty joint's sensor estimate reads as its own kind (offset or gain):")
    print_table(table)
    print(f"{len(rows) // (2 * len(SPANS))} episodes in {time.perf_counter() - started:.0f} s")
    write_results("bench_sensor_onset", rows, {"episodes_per_case": args.episodes_per_case,
                                               "restart_deg": args.restart_deg, "seed": args.seed,
                                               "summary": table})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
