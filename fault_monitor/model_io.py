"""Saving and loading classifier models: models/dcnn.pt (a state_dict) + models/dcnn.json.

The .pt file holds tensors only and is read with torch.load(weights_only=True); the
.json file says what the weights mean (architecture, label set, window N1, fusion,
normalisation, protocol, dataset, metrics, code version) and carries the .pt file's
SHA-256. Loading refuses, with a ModelLoadError naming the file and the problem: a
missing file, a truncated or corrupted file, metadata that does not match (label set,
N1, fusion, hash, tensor shapes), and a file carrying pickled code.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.fusion import Fusion
from fault_monitor.labels import NUM_CLASSES, label_set_signature
from fault_monitor.model_input import input_channels
from fault_monitor.resources import share_path

FORMAT = "fault_monitor.model/1"
DEFAULT_MODEL = "models/dcnn.pt"
ARCHITECTURES = {"DCNN": DCNN}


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
    """A classifier ready for inference: module in eval mode plus its metadata."""

    module: torch.nn.Module
    meta: dict
    path: Path

    @property
    def window(self) -> int:
        return int(self.meta["window"])

    @property
    def fusion(self) -> Fusion:
        return Fusion.from_dict(self.meta["fusion"])

    @property
    def context(self) -> bool:
        return bool(self.meta.get("context", False))

    @property
    def model_id(self) -> str:
        return str(self.meta["model_id"])

    @property
    def log_prior(self) -> np.ndarray | None:
        """alpha * log(class prior): the operating point chosen at training (see train.py)."""
        prior = self.meta.get("operating_point")
        if not prior:
            return None
        return float(prior["alpha"]) * np.log(np.asarray(prior["class_prior"], dtype=np.float64))

    def predict_proba(self, x: np.ndarray, operating_point: bool = True) -> np.ndarray:
        """(B, C, N1) classifier input -> (B, 10) class probabilities.

        The network is trained on class-balanced epochs, so its softmax assumes equal class
        frequencies; at the operating point the probabilities are re-weighted by the class
        prior of real operation to the power alpha (alpha = 0: the raw network)."""
        with torch.inference_mode():
            logits = self.module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)))
        log_prior = self.log_prior if operating_point else None
        if log_prior is not None:
            logits = logits + torch.from_numpy(log_prior.astype(np.float32))
        return torch.softmax(logits, dim=1).numpy()


def save_model(module: torch.nn.Module, path: str | Path, meta: dict) -> dict:
    """Write the state_dict and its metadata; returns the metadata as written."""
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
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelLoadError(f"{meta_path}: corrupt metadata ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelLoadError(f"{meta_path}: not a fault_monitor model description (format {FORMAT!r} expected)")
    for key in ("architecture", "window", "channels", "fusion", "sha256", "model_id"):
        if key not in meta:
            raise ModelLoadError(f"{meta_path}: metadata lacks {key!r}")
    return meta


def load_model(path: str | Path | None = None, expect_window: int | None = None,
               expect_fusion: Fusion | None = None) -> LoadedModel:
    """Load and verify a model; raise ModelLoadError with a precise reason otherwise."""
    path = Path(path) if path is not None else default_model_path()
    if not path.is_file():
        raise ModelLoadError(f"{path}: model file not found")
    meta = _read_metadata(path)
    meta_path = metadata_path(path)
    if meta.get("labels") != label_set_signature():
        raise ModelLoadError(f"{meta_path}: trained on another label set {meta.get('labels')}; "
                             f"this build uses {label_set_signature()}")
    if expect_window is not None and int(meta["window"]) != expect_window:
        raise ModelLoadError(f"{meta_path}: window N1 = {meta['window']}, expected {expect_window}")
    try:
        fusion = Fusion.from_dict(meta["fusion"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelLoadError(f"{meta_path}: invalid fusion entry ({exc})") from None
    if expect_fusion is not None and fusion != expect_fusion:
        raise ModelLoadError(f"{meta_path}: fusion {fusion} differs from the expected {expect_fusion}")
    joints = len(meta.get("joint_names") or fusion.a)
    expected_channels = input_channels(fusion.channels, joints, bool(meta.get("context", False)))
    if expected_channels != int(meta["channels"]):
        raise ModelLoadError(f"{meta_path}: {meta['channels']} input channels, but fusion mode {fusion.mode!r} with "
                             f"context={bool(meta.get('context', False))} over {joints} joints needs {expected_channels}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"{path}: refused: the file carries pickled code or objects, not only tensors "
                             f"({first})") from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"{path}: truncated or corrupted model file ({first})") from None
    if sha256_of(path) != meta["sha256"]:
        raise ModelLoadError(f"{path}: contents do not match {meta_path.name} (SHA-256 differs): "
                             "the weights were replaced or damaged")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelLoadError(f"{path}: not a state_dict of tensors")
    builder = ARCHITECTURES.get(meta["architecture"])
    if builder is None:
        raise ModelLoadError(f"{meta_path}: unknown architecture {meta['architecture']!r}")
    module = builder(int(meta["window"]), int(meta["channels"]), NUM_CLASSES)
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        raise ModelLoadError(f"{path}: weights do not fit a {meta['architecture']} with N1 = {meta['window']} "
                             f"and {meta['channels']} channel(s) ({str(exc).splitlines()[0]})") from None
    module.eval()
    return LoadedModel(module=module, meta=meta, path=path)
