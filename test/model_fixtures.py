"""Small real models for tests that exercise mechanics rather than accuracy."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.fusion import Fusion
from fault_monitor.model_input import InputSpec
from fault_monitor.model_io import default_model_path, save_model
from fault_monitor.observability import ObservabilityConfig
from sim_joint.robot import JOINT_NAMES


def write_untrained_model(path: Path, window: int = 256, kind: str = "residual", context: bool = True,
                          seed: int = 0) -> Path:
    """Save a randomly initialised DCNN exactly like a trained one (kind: residual, fused, two_channel)."""
    torch.manual_seed(seed)
    spec = InputSpec(kind=kind, context=context, fusion=Fusion(mode=kind if kind != "residual" else "two_channel"))
    model = DCNN(window, spec.channels)
    save_model(model, path, {"architecture": "DCNN", "window": window, "channels": spec.channels,
                             "input": spec.to_dict(), "joint_names": list(JOINT_NAMES), "protocol": "none",
                             "observability": ObservabilityConfig().to_dict(), "metrics": {}})
    return path


def trained_model() -> Path | None:
    """Return the model under test: $FAULT_MONITOR_TEST_MODEL (a candidate), else the shipped one, if it exists."""
    path = Path(os.environ.get("FAULT_MONITOR_TEST_MODEL") or default_model_path())
    return path if path.is_file() else None


def monitor_model(tmp_path: Path) -> str:
    """Return a trained model when there is one; otherwise an untrained one (enough where labels are not judged)."""
    model = trained_model()
    return str(model) if model is not None else str(write_untrained_model(tmp_path / "untrained.pt"))
