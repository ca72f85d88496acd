"""Print one episode's sensor fit for one joint over time: what the offset rule-out reads.

    .venv/bin/python tools/sensor_fit_trace.py --data data/unseen --episode 20 --joint wrist1_joint

The episode's streams go through the model's own residual front end (windows.episode_signals'
route: the episode's identified robot, the model's ResidualConfig), and every `--every` ms from
`--before` s ahead of the onset to `--after` s past it the line gives the joint's offset estimate
and standard error (degrees; the fit's sign is -f_b), its gain estimate (kappa) and standard
error, and `fit_age` (s since the fit last forgot its past). README "An offset ruled out too
early" quotes episode 20's lines.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.model_io import load_model_or_refuse
from fault_monitor.residuals import ResidualFilter
from fault_monitor.windows import episode_robot


def trace_lines(dataset: Dataset, episode: int, joint: str, model, before: float, after: float,
                every_ms: int) -> list[str]:
    """Return the header and one line per `every_ms` around the onset (ValueError naming a bad choice)."""
    names = tuple(dataset.header.get("joint_names", ()))
    if joint not in names:
        raise ValueError(f"--joint {joint!r}: the dataset's joints are {', '.join(names)}")
    records = [r for r in dataset.records if r.episode_id == episode]
    if not records:
        raise ValueError(f"--episode {episode}: not in {dataset.root} (episodes {dataset.records[0].episode_id}.."
                         f"{dataset.records[-1].episode_id})")
    record = records[0]
    arrays = dataset.load(record)
    block = ResidualFilter(episode_robot(record, arrays, names), model.spec.residual).process(
        arrays["q_sensor"], arrays["v_sensor"], arrays["tau_meas"])
    j, onset, spec = names.index(joint), float(record.spec.get("onset_s", 0.0)), record.spec
    fault = spec.get("fault") or {}
    faulty = names[spec["fault_joint"]] if spec.get("fault_joint", -1) >= 0 else "no joint"
    lines = [f"episode {episode}: {spec.get('label')} on {faulty}, onset {onset:.3f} s, sensor offset "
             f"{math.degrees(fault.get('sensor_offset', 0.0)):+.2f} deg, actuator offset "
             f"{fault.get('actuator_offset', 0.0):+.2f} N m; {joint}'s fit:",
             "   t s  after onset s  offset deg  std deg    gain   gain std  fit_age s"]
    first = max(0, int(round((onset - before) * 1000)))
    last = min(block.offset.shape[0] - 1, int(round((onset + after) * 1000)))
    for k in range(first, last + 1, every_ms):
        lines.append(f"{k / 1000:6.3f}  {k / 1000 - onset:+13.3f}  {math.degrees(block.offset[k, j]):+10.3f}  "
                     f"{math.degrees(block.offset_std[k, j]):7.3f}  {block.gain[k, j]:+7.4f}  "
                     f"{block.gain_std[k, j]:8.4f}  {block.fit_age[k, j]:9.3f}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--episode", type=int, required=True)
    parser.add_argument("--joint", required=True, help="a joint name of the dataset")
    parser.add_argument("--model", type=Path, default=None, help="model .pt whose front end to use (default: shipped)")
    parser.add_argument("--before", type=float, default=0.1, help="seconds before the onset")
    parser.add_argument("--after", type=float, default=2.0, help="seconds after the onset")
    parser.add_argument("--every", type=int, default=100, help="ms between lines")
    args = parser.parse_args(argv)
    if args.every < 1 or not all(math.isfinite(x) and x >= 0 for x in (args.before, args.after)):
        parser.error(f"--every must be >= 1 ms and --before/--after finite and >= 0, got {args.every}, "
                     f"{args.before}, {args.after}")
    model = load_model_or_refuse(parser, args.model)
    if model.spec.kind != "residual":
        parser.error(f"--model {model.path}: not a residual model: it has no sensor fit")
    try:
        print("\n".join(trace_lines(Dataset(args.data), args.episode, args.joint, model, args.before, args.after,
                                    args.every)))
    except (DatasetError, ValueError) as exc:
        parser.error(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
