"""`calibrate`: identify an arm's dynamics from a bag of it running HEALTHY, for the monitor.

    calibrate healthy_run.mcap -o arm_calibration.json [--payload 1.5] [--joint-map j1:=shoulder_joint ...]
    monitor --ros-args -p calibration:=arm_calibration.json
    replay robot.mcap --calibration arm_calibration.json

Reads /joint_states (position, velocity, effort = measured torque) from any bag format
replay reads, splits it into stretches of consecutive 1 ms samples (at least 1 s each),
and fits the link inertial parameters, friction and reflected rotor inertia to them
(fault_monitor/identification.py). Prints, per joint, the filtered torque residual with the
URDF and with the identified model: what model error the monitor no longer sees. Run it on
a minute or more of varied motion; directions the run does not excite keep the URDF's values.
Each effort sample is paired with the motion it drove as the model's residuals pair them
(`--torque-lead`, fault_monitor/residuals.py; by default as `--model`, the shipped model, does;
the file records it and the monitor refuses a calibration paired otherwise than its model). The
fit with the other pairing is printed too: where it is lower on every joint, the arm's stream
has the other timing.
Exit status 2 when the bag gives no usable stretch.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from fault_monitor.bag import BagError, open_bag
from fault_monitor.identification import IdentificationConfig, identify
from fault_monitor.model_io import ModelLoadError, read_input_spec
from fault_monitor.output_paths import OutputPathError, prepare_directory, prepare_file
from fault_monitor.pipeline.decode import decode_joint_states
from fault_monitor.replay.metadata import resolve_payload
from fault_monitor.residuals import TORQUE_LEADS
from fault_monitor.robot_model import RobotModelError, RobotParameters, build_robot_model
from fault_monitor.ros.monitor_parameters import DEFAULT_JOINTS

MIN_STRETCH = 1000      # samples (1 s)


def read_states(bag: Path, topic: str, joints: tuple[str, ...], joint_map: dict[str, str]) -> list[np.ndarray]:
    """Stretches (T, 3, J) of consecutive samples: position, velocity, effort of the monitored joints."""
    datas = []
    with open_bag(bag) as reader:
        for m in reader:
            if m.topic == topic:
                datas.append(m.data)
    rows = decode_joint_states("joint_states", datas, Counter())
    stamps, values = [], []
    for run in rows:
        names = [joint_map.get(n, n) for n in run.names]
        if not set(joints) <= set(names) or run.columns.get("velocity") is None:
            continue
        cols = [names.index(n) for n in joints]
        stamps.append(run.stamps_ns)
        values.append(np.stack([run.columns[f][:, cols] for f in ("position", "velocity", "effort")], axis=1))
    if not stamps:
        return []
    stamps_all, values_all = np.concatenate(stamps), np.concatenate(values)
    order = np.argsort(stamps_all, kind="stable")
    index = (stamps_all[order] + 500_000) // 1_000_000
    values_all = values_all[order]
    breaks = np.flatnonzero(np.diff(index) != 1) + 1
    return [part for part in np.split(values_all, breaks) if len(part) >= MIN_STRETCH
            and np.isfinite(part).all()]


def parse_map(pairs: list[str]) -> dict[str, str]:
    out = {}
    for pair in pairs:
        source, sep, target = pair.partition(":=")
        if not (sep and source and target):
            raise ValueError(f"--joint-map {pair!r}: expected FROM:=TO")
        out[source] = target
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="calibrate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", type=Path)
    parser.add_argument("-o", "--output", type=Path, default=Path("calibration.json"))
    parser.add_argument("--topic", default="/joint_states")
    parser.add_argument("--robot-description", default=None, help="URDF file or text (default: the shipped URDF)")
    parser.add_argument("--payload", type=float, default=None,
                        help="payload as configured on the controller, kg (default: the bag's metadata, else 0)")
    parser.add_argument("--joints", default=",".join(DEFAULT_JOINTS), help="comma-separated monitored joints")
    parser.add_argument("--joint-map", action="append", default=[], metavar="FROM:=TO")
    parser.add_argument("--model", type=Path, default=None,
                        help="pair torque and state as this model's residuals do (default: the shipped model)")
    parser.add_argument("--torque-lead", type=int, choices=TORQUE_LEADS, default=None,
                        help="pair each effort sample with the state this many samples before it "
                        "(fault_monitor/residuals.py; default: as --model does)")
    args = parser.parse_args(argv)
    joints = tuple(j for j in args.joints.split(",") if j)
    try:
        # refused before the identification, not after it (it had been a traceback, the work lost)
        prepare_file(args.output, "--output")
        # the monitor refuses a calibration paired otherwise than its model: pair as the model does
        lead = args.torque_lead if args.torque_lead is not None else read_input_spec(args.model).residual.torque_lead
        payload = resolve_payload(args.payload, args.bag, True)
        if payload.note:
            print(f"calibrate: {payload.note}", file=sys.stderr)
        robot = build_robot_model(args.robot_description, joints, RobotParameters(payload_kg=payload.kg))
        stretches = read_states(args.bag, args.topic, joints, parse_map(args.joint_map))
        if not stretches:
            raise ValueError(f"{args.bag}: no stretch of {MIN_STRETCH} consecutive 1 ms samples of {args.topic} with "
                             f"position, velocity and effort of {', '.join(joints)}")
        segments = [(s[:, 0], s[:, 1], s[:, 2]) for s in stretches]
        calibration = identify(robot, segments, IdentificationConfig(torque_lead=lead),
                               source=str(args.bag))
        other = identify(robot, segments, IdentificationConfig(torque_lead=1 - lead))
    except (BagError, ModelLoadError, RobotModelError, ValueError) as exc:   # OutputPathError is a ValueError
        print(f"calibrate: {exc}", file=sys.stderr)
        return 2
    try:
        prepare_directory(args.output.parent, "--output", args.output)
        calibration.save(args.output)
    except OutputPathError as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"calibrate: --output {args.output}: cannot write the calibration ({exc.strerror})", file=sys.stderr)
        return 2
    samples = sum(len(s) for s in stretches)
    print(f"identified from {samples} samples in {len(stretches)} stretch(es) of {args.bag} with --torque-lead "
          f"{lead}; wrote {args.output}")
    print("joint            residual rms with the URDF -> identified (N m, filtered)")
    for name, before, after in zip(joints, calibration.rms_nominal, calibration.rms_identified):
        print(f"{name:16s} {before:8.4f} -> {after:8.4f}")
    # which sample's torque drove the measured motion is the stream's own timing: say which pairing fits it
    print(f"identified residual rms with --torque-lead {other.torque_lead}: "
          + " ".join(f"{x:.4f}" for x in other.rms_identified) + " N m"
          + (f" (lower on {sum(np.less(other.rms_identified, calibration.rms_identified))} of {len(joints)} joints)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
