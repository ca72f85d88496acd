"""Join trained models into one ensemble model file (classifiers/ensemble.py).

    .venv/bin/python tools/ensemble_models.py --members models/dcnn.pt data/exp/seed1.pt \
        --out data/exp/ensemble.pt

The members must read the same input the same way: the same window, input description
(front end, noise calibration, estimator), observability floors, joint names and class prior,
so that one route of windows feeds them all; a member that differs is refused by name. The
ensemble's metadata is the first member's, with `members` (each member's model_id, sha256,
training seed and command) added and its test-split metrics dropped: they were the first
member's, not the ensemble's (score it with `evaluate`). It keeps the first member's
operating point, class-wise powers included.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from fault_monitor.classifiers.ensemble import Ensemble
from fault_monitor.model_io import MAX_MEMBERS, LoadedModel, ModelLoadError, load_model, save_model
from fault_monitor.version import code_version

# What every member must share: the windows' route and meaning (the operating point's prior included).
SHARED = ("architecture", "window", "channels", "input", "observability", "joint_names", "labels")


def member_record(model: LoadedModel) -> dict:
    training = model.meta.get("training") or {}
    return {"model_id": model.model_id, "sha256": model.meta["sha256"], "seed": training.get("seed"),
            "best_epoch": training.get("best_epoch"), "command": model.meta.get("command")}


def ensemble_metadata(members: list[LoadedModel], command: str) -> dict:
    """The first member's metadata with the members listed; refuse members that read their input differently."""
    first = members[0]
    for other in members[1:]:
        for key in SHARED:
            if other.meta.get(key) != first.meta.get(key):
                raise ModelLoadError(f"{other.path}: its {key} differs from {first.path.name}'s: the members "
                                     "must read the same windows")
        prior, mine = (first.meta.get("operating_point") or {}), (other.meta.get("operating_point") or {})
        if prior.get("class_prior") != mine.get("class_prior"):
            raise ModelLoadError(f"{other.path}: its class prior differs from {first.path.name}'s (trained on "
                                 "other data): one operating point cannot serve both")
        if other.meta.get("members"):
            raise ModelLoadError(f"{other.path}: is an ensemble already; give its members instead")
    if first.meta.get("members"):
        raise ModelLoadError(f"{first.path}: is an ensemble already; give its members instead")
    drop = ("sha256", "model_id", "metrics", "history", "command", "created", "code_version")
    return {k: v for k, v in first.meta.items() if k not in drop} | {
        "members": [member_record(m) for m in members], "metrics": {},
        "code_version": code_version(), "command": command,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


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
