"""Joining trained models into one ensemble model file: which members fit together, and its metadata.

The members must read the same input the same way: the same window, input description
(front end, noise calibration, estimator), observability floors, joint names and class prior,
so that one route of windows feeds them all; a member that differs is refused by name. The
ensemble's metadata is the first member's, with `members` (each member's model_id, sha256,
training seed and command) added and its test-split metrics dropped: they were the first
member's, not the ensemble's (score it with `evaluate`). It keeps the first member's
operating point, class-wise powers included; the members' class priors (counted on their own
training windows) may differ by at most 10 % of a class's. The module is
classifiers/ensemble.py; tools/ensemble_models.py is the command.
"""

from __future__ import annotations

import time

import numpy as np

from fault_monitor.model_io import LoadedModel, ModelLoadError
from fault_monitor.version import code_version

# What every member must share: the windows' route and meaning (the operating point's prior apart).
SHARED = ("architecture", "window", "channels", "input", "observability", "joint_names", "labels")


def shared_value(model: LoadedModel, key: str) -> object:
    """`key` as the loader reads it: input and observability normalised (a key older files lack is its default)."""
    if key == "input":
        return model.spec.to_dict()
    if key == "observability":
        return model.observability.to_dict()
    return model.meta.get(key)


# The class prior is counted on each member's training windows after its own random command dropout:
# members trained on the same data differ by about 1 % (seeds 0 and 1: 0.0001 absolute at most).
PRIOR_TOLERANCE = 0.1


def priors_agree(first: LoadedModel, other: LoadedModel) -> bool:
    a = np.asarray((first.meta.get("operating_point") or {}).get("class_prior") or [], dtype=np.float64)
    b = np.asarray((other.meta.get("operating_point") or {}).get("class_prior") or [], dtype=np.float64)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= PRIOR_TOLERANCE * np.maximum(a, b)))


def member_record(model: LoadedModel) -> dict:
    training = model.meta.get("training") or {}
    return {"model_id": model.model_id, "sha256": model.meta["sha256"], "seed": training.get("seed"),
            "best_epoch": training.get("best_epoch"), "command": model.meta.get("command")}


def ensemble_metadata(members: list[LoadedModel], command: str) -> dict:
    """Return the first member's metadata with the members listed; refuse members that read their input differently."""
    first = members[0]
    for other in members[1:]:
        for key in SHARED:
            if shared_value(other, key) != shared_value(first, key):
                raise ModelLoadError(f"{other.path}: its {key} differs from {first.path.name}'s: the members "
                                     "must read the same windows")
        if not priors_agree(first, other):
            raise ModelLoadError(f"{other.path}: its class prior differs from {first.path.name}'s by more than "
                                 f"{PRIOR_TOLERANCE:.0%} (trained on other data): one operating point cannot "
                                 "serve both")
        if other.meta.get("members"):
            raise ModelLoadError(f"{other.path}: is an ensemble already; give its members instead")
    if first.meta.get("members"):
        raise ModelLoadError(f"{first.path}: is an ensemble already; give its members instead")
    drop = ("sha256", "model_id", "metrics", "history", "command", "created", "code_version")
    return {k: v for k, v in first.meta.items() if k not in drop} | {
        "members": [member_record(m) for m in members], "metrics": {},
        "code_version": code_version(), "command": command,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
