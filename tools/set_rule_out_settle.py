"""Set how long a model's offset rule-out waits after the sensor fit forgot its past.

    .venv/bin/python tools/set_rule_out_settle.py --model models/dcnn.pt --seconds 3

The weights are untouched (same sha256 and model_id); the metadata's observability gains
`offset_rule_out_settle_s` (observability.py): a window counts an offset claim as its healthy
twin only once every one of its samples has that long of fit behind it since a restart at an
onset (or the stream's start). `train` writes it for new models (RULE_OUT_SETTLE_TIME_CONSTANTS
of the estimator's time constant); this tool gives it to a model trained before, and to the
copies a validation grid compares (README, "An offset ruled out too early").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from fault_monitor.model_io import check_metadata, load_model_or_refuse, metadata_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped one)")
    parser.add_argument("--seconds", type=float, required=True,
                        help="the wait after the fit last forgot its past (0: rule out at once)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.seconds) and args.seconds >= 0):
        parser.error(f"--seconds must be a finite number of seconds >= 0, got {args.seconds}")
    model = load_model_or_refuse(parser, args.model)
    if not model.observability.offset_rule_out:
        parser.error(f"--model {model.path}: has no offset rule-out (its sensor fit does not restart at an onset): "
                     "there is nothing to wait for")
    path = metadata_path(model.path)
    meta = json.loads(path.read_text())
    meta["observability"]["offset_rule_out_settle_s"] = args.seconds
    check_metadata(meta, path)    # refused before anything is written
    path.write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n")
    print(f"{path}: the offset rule-out waits {args.seconds:g} s after the sensor fit forgot its past")
    return 0


if __name__ == "__main__":
    sys.exit(main())
