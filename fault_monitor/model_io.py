"""Saving and loading classifier models: models/dcnn.pt (a state_dict) + models/dcnn.json.

The .pt file holds tensors only and is read with torch.load(weights_only=True), and only
after its SHA-256 matches the one its .json records; the .json says what the weights mean
(architecture, label set, window N1, input, observability, normalisation, operating point,
data, metrics, code version). Every field the monitor relies on is checked before anything
is allocated or unpickled: `ModelLoadError` names the file and the problem (a missing or
damaged file, a window that is not a multiple of 256 or absurdly large, channel counts that
do not fit the input, a class prior of the wrong length or with zeros, joint names that are
not a list of names, a file carrying pickled code).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import pickle
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fault_monitor.labels import CODES, MAX_ALPHA, NUM_CLASSES, label_set_signature
from fault_monitor.model_input import InputSpec, spec_from_metadata
from fault_monitor.observability import ObservabilityConfig
from fault_monitor.resources import share_path

if TYPE_CHECKING:
    import torch

FORMAT = "fault_monitor.model/1"
DEFAULT_MODEL = "models/dcnn.pt"
# name -> the module defining it; imported (with torch) only when weights are read
ARCHITECTURES = {"DCNN": "fault_monitor.classifiers.dcnn"}
MAX_WINDOW = 16384          # 16 s at 1 kHz: beyond this a window is a mistake, not a choice
MAX_CHANNELS = 1024
MAX_JOINTS = 64
MAX_MEMBERS = 16            # networks of one ensemble (classifiers/ensemble.py)


class ModelLoadError(RuntimeError):
    """The model cannot be used; the message names the file and the problem."""


def default_model_path() -> Path:
    return share_path(DEFAULT_MODEL)


def metadata_path(model_path: str | Path) -> Path:
    return Path(model_path).with_suffix(".json")


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass
class LoadedModel:
    """A classifier ready for inference: module in eval mode plus its checked metadata."""

    module: torch.nn.Module
    meta: dict
    path: Path
    spec: InputSpec
    observability: ObservabilityConfig
    log_prior: np.ndarray | None        # alpha * log(class prior): the operating point (None: raw network)
    backend: object | None = None       # fault_monitor.inference backend once `use_backend` chose one

    def use_backend(self, prefer: str = "auto", threads: int = 1) -> str:
        """Run inference through the fastest backend reproducing the module (inference/); its description."""
        from fault_monitor.inference import InferenceBackend

        self.backend = InferenceBackend.for_module(self.module, self.model_id, (self.spec.channels, self.window),
                                                   prefer=prefer, threads=threads)
        return self.backend.describe()

    @property
    def window(self) -> int:
        return int(self.meta["window"])

    @property
    def context(self) -> bool:
        return self.spec.context

    @property
    def model_id(self) -> str:
        return str(self.meta["model_id"])

    @property
    def joint_names(self) -> list[str]:
        return list(self.meta.get("joint_names") or [])

    def set_alpha(self, alpha: float) -> None:
        """Move the operating point to the class prior to the power `alpha` for every class (0: the raw network).

        alpha trades fault recall against labels on healthy joints (models/README.md: the
        measured trade); the model's metadata carries its own, class-wise where it has
        `class_alpha`, which this replaces.
        """
        point = self.meta.get("operating_point")
        if not point:
            raise ModelLoadError(f"{self.path}: no operating_point (class prior) in its metadata to re-weight by")
        moved = uniform_operating_point(point, alpha)
        self.log_prior = log_prior_of(moved, metadata_path(self.path))
        self.meta = {**self.meta, "operating_point": moved}

    def at_alpha(self, alpha: float) -> LoadedModel:
        """Return a copy at the power `alpha` for every class (`set_alpha`), sharing the weights; self is unchanged."""
        moved = replace(self)
        moved.set_alpha(alpha)
        return moved

    def logits(self, x: np.ndarray) -> np.ndarray:
        if self.backend is not None:
            return self.backend.logits(x)
        import torch

        with torch.inference_mode():
            return self.module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).numpy()

    def predict_proba(self, x: np.ndarray, operating_point: bool = True) -> np.ndarray:
        """(B, C, N1) classifier input -> (B, 10) class probabilities.

        The network is trained on class-balanced epochs, so its softmax assumes equal class
        frequencies; at the operating point the probabilities are re-weighted by the class
        prior of real operation to the power alpha (alpha = 0: the raw network).
        """
        return probabilities(self.logits(x), self.log_prior if operating_point else None)


def probabilities(logits: np.ndarray, log_prior: np.ndarray | None) -> np.ndarray:
    z = logits.astype(np.float64) + (log_prior if log_prior is not None else 0.0)
    z -= z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(axis=1, keepdims=True)).astype(np.float32)


def save_model(module: torch.nn.Module, path: str | Path, meta: dict) -> dict:
    """Write the state_dict and its metadata; returns the metadata as written."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(module.state_dict(), path)
    digest = sha256_of(path)
    meta = {"format": FORMAT, "labels": label_set_signature()} | meta | {
        "sha256": digest, "model_id": f"{meta.get('architecture', 'model').lower()}-{digest[:12]}"}
    metadata_path(path).write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n")
    return meta


def _read_metadata(path: Path) -> dict:
    meta_path = metadata_path(path)
    if not meta_path.is_file():
        raise ModelLoadError(f"{meta_path}: metadata file not found (it must sit beside {path.name})")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
        raise ModelLoadError(f"{meta_path}: corrupt metadata ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelLoadError(f"{meta_path}: not a fault_monitor model description (format {FORMAT!r} expected)")
    for key in ("architecture", "window", "channels", "sha256", "model_id"):
        if key not in meta:
            raise ModelLoadError(f"{meta_path}: metadata lacks {key!r}")
    return meta


def _integer(meta: dict, key: str, low: int, high: int, where: Path) -> int:
    value = meta.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ModelLoadError(f"{where}: {key} = {value!r}, expected an integer in [{low}, {high}]")
    return value


def check_metadata(meta: dict, meta_path: Path) -> tuple[InputSpec, ObservabilityConfig, np.ndarray | None]:
    """Every field inference relies on; returns the input, observability and log prior."""
    if meta.get("labels") != label_set_signature():
        raise ModelLoadError(f"{meta_path}: trained on another label set {meta.get('labels')}; "
                             f"this build uses {label_set_signature()}")
    if meta["architecture"] not in ARCHITECTURES:
        raise ModelLoadError(f"{meta_path}: unknown architecture {meta['architecture']!r}")
    window = _integer(meta, "window", 256, MAX_WINDOW, meta_path)
    if window % 256:
        raise ModelLoadError(f"{meta_path}: window N1 = {window} is not a multiple of 256")
    channels = _integer(meta, "channels", 1, MAX_CHANNELS, meta_path)
    names = meta.get("joint_names", [])
    if (not isinstance(names, list) or len(names) > MAX_JOINTS
            or not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names)):
        raise ModelLoadError(
            f"{meta_path}: joint_names must be a list of distinct non-empty names, got {names!r}"[:300])
    try:
        spec = spec_from_metadata(meta)
        observability = ObservabilityConfig.from_dict(meta["observability"]) if meta.get("observability") \
            else ObservabilityConfig()
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelLoadError(f"{meta_path}: invalid input description ({exc!r})"[:300]) from None
    members = meta.get("members")
    if members is not None and (not isinstance(members, list) or not 2 <= len(members) <= MAX_MEMBERS
                                or not all(isinstance(m, dict) and isinstance(m.get("model_id"), str)
                                           for m in members)):
        raise ModelLoadError(f"{meta_path}: members must list 2 to {MAX_MEMBERS} networks, each with its "
                             f"model_id, got {members!r}"[:300])
    if names and spec.joints != len(names):
        raise ModelLoadError(f"{meta_path}: the input covers {spec.joints} joints, joint_names lists {len(names)}")
    if spec.channels != channels:
        raise ModelLoadError(f"{meta_path}: {channels} input channels, but the input {spec.kind!r} "
                             f"(context={spec.context}) over {spec.joints} joints needs {spec.channels}")
    if observability.offset_rule_out and not (spec.kind == "residual"
                                              and spec.residual.estimator.estimate_is_the_offset):
        # the rule reads the window's estimate as the offset itself (observability.py)
        raise ModelLoadError(f"{meta_path}: observability offset_rule_out needs a sensor fit that restarts at an "
                             f"onset (input.residual.estimator restart_jump > 0) without misfit_scaling")
    if spec.kind == "residual" and len(spec.residual.noise) != spec.joints:
        raise ModelLoadError(f"{meta_path}: residual noise has {len(spec.residual.noise)} values for "
                             f"{spec.joints} joints")
    return spec, observability, log_prior_of(meta.get("operating_point"), meta_path)


def read_input_spec(path: str | Path | None = None) -> InputSpec:
    """Return the input a model file expects, from its metadata alone (no weights read, no torch imported)."""
    path = Path(path) if path is not None else default_model_path()
    meta = _read_metadata(path)
    return check_metadata(meta, metadata_path(path))[0]


CLASS_ALPHA_KEYS = ("class_alpha", "class_alpha_chosen_by")   # a class-wise operating point's own keys


def uniform_operating_point(point: dict, alpha: float) -> dict:
    """Return `point` with the power `alpha` for every class (its class-wise keys dropped)."""
    return {key: value for key, value in point.items() if key not in CLASS_ALPHA_KEYS} | {"alpha": float(alpha)}


def class_powers(point: dict) -> np.ndarray:
    """(10,) the power of each class's prior: `class_alpha` where the operating point has one, else alpha."""
    if point.get("class_alpha") is not None:
        return np.asarray(point["class_alpha"], dtype=np.float64)
    return np.full(NUM_CLASSES, float(point["alpha"]))


def describe_operating_point(point: dict | None) -> str:
    """'0.75', or '0.75 (F1 F2 F3 F5 F9 0.25)' for a class-wise one: what /diagnostics and reports print."""
    if not point:
        return "none"
    powers, alpha = class_powers(point), float(point["alpha"])
    others: dict[float, list[str]] = {}
    for code, power in zip(CODES, powers.tolist()):
        if power != alpha:
            others.setdefault(power, []).append(code)
    return f"{alpha:g}" + "".join(f" ({' '.join(codes)} {power:g})" for power, codes in others.items())


def log_prior_of(point: object, where: Path) -> np.ndarray | None:
    """Return the log prior added to the logits at an operating point (None without one); refuse a bad one by name."""
    if not point:
        return None
    try:
        prior = np.asarray(point["class_prior"], dtype=np.float64)  # type: ignore[index]
        alpha = float(point["alpha"])  # type: ignore[index]
        powers = class_powers(point)  # type: ignore[arg-type]
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelLoadError(f"{where}: invalid operating_point ({exc!r})") from None
    if prior.shape != (NUM_CLASSES,) or not np.all(np.isfinite(prior)) or np.any(prior <= 0):
        raise ModelLoadError(f"{where}: operating_point.class_prior needs {NUM_CLASSES} finite values > 0, "
                             f"got {prior.tolist()}"[:300])
    if not (math.isfinite(alpha) and 0.0 <= alpha <= MAX_ALPHA):
        raise ModelLoadError(f"{where}: operating_point.alpha = {alpha} outside [0, {MAX_ALPHA:g}]")
    if powers.shape != (NUM_CLASSES,) or not np.all(np.isfinite(powers)) or np.any(powers < 0) \
            or np.any(powers > MAX_ALPHA):
        raise ModelLoadError(f"{where}: operating_point.class_alpha needs {NUM_CLASSES} values in "
                             f"[0, {MAX_ALPHA:g}], got {powers.tolist()}"[:300])
    return powers * np.log(prior / prior.sum())


def _read_state(path: Path, meta: dict) -> dict:
    digest = meta.get("sha256")
    if not isinstance(digest, str) or len(digest) != 64:
        raise ModelLoadError(f"{metadata_path(path)}: sha256 must be 64 hex digits")
    if sha256_of(path) != digest:  # before anything is unpickled
        raise ModelLoadError(f"{path}: contents do not match {metadata_path(path).name} (SHA-256 differs): "
                             "the weights were replaced or damaged")
    import torch   # only here: help, metadata checks and their refusals never pay its import (~2 s)

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"{path}: refused: the file carries pickled code or objects, not only tensors "
                             f"({first})") from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"{path}: truncated or corrupted model file ({first})") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelLoadError(f"{path}: not a state_dict of tensors")
    return state


def build_module(meta: dict) -> torch.nn.Module:
    """Return the untrained module that checked metadata describes: one network, or an Ensemble of `members`."""
    from fault_monitor.classifiers.ensemble import Ensemble

    architecture = getattr(importlib.import_module(ARCHITECTURES[meta["architecture"]]), meta["architecture"])

    def network() -> torch.nn.Module:
        return architecture(int(meta["window"]), int(meta["channels"]), NUM_CLASSES)

    members = meta.get("members")
    return Ensemble([network() for _ in members]) if members else network()


def describe_architecture(meta: dict) -> str:
    """Return what error messages call the module: 'a DCNN', or 'an ensemble of 2 DCNNs'."""
    members = meta.get("members")
    return f"an ensemble of {len(members)} {meta['architecture']}s" if members else f"a {meta['architecture']}"


def load_model(path: str | Path | None = None, expect_window: int | None = None) -> LoadedModel:
    """Load and verify a model; raise ModelLoadError with a precise reason otherwise."""
    path = Path(path) if path is not None else default_model_path()
    if path.is_dir():
        raise ModelLoadError(f"{path}: is a directory, not a model file (give the .pt file inside it)")
    if not path.is_file():
        raise ModelLoadError(f"{path}: model file not found")
    meta = _read_metadata(path)
    meta_path = metadata_path(path)
    spec, observability, log_prior = check_metadata(meta, meta_path)
    if expect_window is not None and int(meta["window"]) != expect_window:
        raise ModelLoadError(f"{meta_path}: window N1 = {meta['window']}, expected {expect_window}")
    state = _read_state(path, meta)
    module = build_module(meta)
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        raise ModelLoadError(f"{path}: weights do not fit {describe_architecture(meta)} with N1 = {meta['window']} "
                             f"and {meta['channels']} channel(s) ({str(exc).splitlines()[0]})") from None
    if not all(bool(t.isfinite().all()) for t in state.values() if t.is_floating_point()):
        raise ModelLoadError(f"{path}: weights contain NaN or infinite values")
    module.eval()
    return LoadedModel(module=module, meta=meta, path=path, spec=spec, observability=observability,
                       log_prior=log_prior)


def load_model_or_refuse(parser, path: str | Path | None) -> LoadedModel:
    """`load_model` for a command line: a model that cannot be loaded ends it through `parser.error`, named."""
    try:
        return load_model(path)
    except ModelLoadError as exc:
        parser.error(f"--model: {exc}")
