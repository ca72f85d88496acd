"""Give a model a class-wise operating point: some classes' prior to another power than alpha.

    .venv/bin/python tools/set_operating_point.py --model models/dcnn.pt \
        --class-alpha F1=0.25 F2=0.25 F3=0.25 F5=0.25 F9=0.25

The weights are untouched (same sha256 and model_id); the metadata's operating_point gains
`class_alpha` (one power per class; the classes not named keep alpha) and says how it was
chosen. `--clear` removes it again. The shipped model's was chosen on bench_monitor's onsets
for the previous release's weights and, for F8, on validation episodes of a seed of their own
(bench/operating_point_search.py; README, "The operating point"): the sensor-side classes need
the lower power to be found in time, the actuator-only ones do not, and at the lower power
they labelled a healthy arm.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fault_monitor.labels import get_label
from fault_monitor.model_io import (ModelLoadError, class_powers, describe_operating_point, load_model,
                                    log_prior_of, metadata_path, uniform_operating_point)


def parse_class_alpha(items: list[str]) -> dict[int, float]:
    out = {}
    for item in items:
        code, _, value = item.partition("=")
        try:
            out[get_label(code).index] = float(value)
        except (KeyError, ValueError):
            raise SystemExit(f"set_operating_point: --class-alpha {item!r}: expected CODE=POWER, e.g. F2=0.25")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped one)")
    parser.add_argument("--class-alpha", nargs="+", default=[], metavar="CODE=POWER")
    parser.add_argument("--clear", action="store_true", help="back to alpha for every class")
    parser.add_argument("--chosen-by", default="validation episodes, seed 20261223: the highest observable balanced "
                        "among the points with every observable class >= 95 % (bench/operating_point_search.py, "
                        "README 'The operating point')")
    args = parser.parse_args(argv)
    if bool(args.class_alpha) == args.clear:
        parser.error("give --class-alpha or --clear")
    try:
        model = load_model(args.model)
    except ModelLoadError as exc:
        print(f"set_operating_point: {exc}", file=sys.stderr)
        return 2
    path = metadata_path(model.path)
    meta = json.loads(path.read_text())
    if not meta.get("operating_point"):
        print(f"set_operating_point: {path}: no operating_point (class prior) to re-weight", file=sys.stderr)
        return 2
    point = uniform_operating_point(meta["operating_point"], meta["operating_point"]["alpha"])
    if not args.clear:
        powers = class_powers(point)
        for index, power in parse_class_alpha(args.class_alpha).items():
            powers[index] = power
        point["class_alpha"] = [round(float(p), 6) for p in powers]
        point["class_alpha_chosen_by"] = args.chosen_by
    meta["operating_point"] = point
    try:
        log_prior_of(point, path)     # refused before anything is written
    except ModelLoadError as exc:
        print(f"set_operating_point: {exc}", file=sys.stderr)
        return 2
    path.write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n")
    print(f"{path}: operating point {describe_operating_point(point)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
