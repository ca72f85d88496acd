"""Join trained models into one ensemble model file (classifiers/ensemble.py, model_ensemble.py).

    .venv/bin/python tools/ensemble_models.py --members models/dcnn.pt data/exp/seed1.pt \
        --out data/exp/ensemble.pt

The members must read the same windows (same window, input, observability floors, joint
names, and class priors within 10 %); one that does not is refused by name. The ensemble keeps
the first member's operating point and metadata, lists its members, and drops the first
member's test metrics (score the ensemble with `evaluate`).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from fault_monitor.classifiers.ensemble import Ensemble
from fault_monitor.model_ensemble import ensemble_metadata
from fault_monitor.model_io import MAX_MEMBERS, ModelLoadError, load_model, save_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=Path, nargs="+", required=True, help="trained model files (.pt)")
    parser.add_argument("--out", type=Path, required=True, help="the ensemble's .pt (its .json beside it)")
    args = parser.parse_args(argv)
    if not 2 <= len(args.members) <= MAX_MEMBERS:
        parser.error(f"--members needs 2 to {MAX_MEMBERS} model files, got {len(args.members)}")
    if len(set(p.resolve() for p in args.members)) != len(args.members):
        parser.error("--members names a file twice")
    try:
        members = [load_model(p) for p in args.members]
        command = "tools/ensemble_models.py " + shlex.join(sys.argv[1:] if argv is None else argv)
        meta = ensemble_metadata(members, command)
    except ModelLoadError as exc:
        print(f"ensemble_models: {exc}", file=sys.stderr)
        return 2
    written = save_model(Ensemble([m.module for m in members]), args.out, meta)
    print(f"wrote {args.out} ({written['model_id']}, {len(members)} members: "
          f"{', '.join(m.model_id for m in members)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
