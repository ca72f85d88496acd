"""Small real models for tests that exercise mechanics rather than accuracy."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.fusion import Fusion
from fault_monitor.model_input import input_channels
from fault_monitor.model_io import default_model_path, save_model
from sim_joint.robot import JOINT_NAMES


def write_untrained_model(path: Path, window: int = 256, mode: str = "two_channel", context: bool = False,
                          seed: int = 0) -> Path:
    """A randomly initialised DCNN saved exactly like a trained one."""
    torch.manual_seed(seed)
    fusion = Fusion(mode=mode)
    channels = input_channels(fusion.channels, len(JOINT_NAMES), context)
    model = DCNN(window, channels)
    save_model(model, path, {"architecture": "DCNN", "window": window, "channels": channels, "context": context,
                             "fusion": fusion.to_dict(), "joint_names": list(JOINT_NAMES), "protocol": "none",
                             "metrics": {}})
    return path


def trained_model() -> Path | None:
    """The model under test: $FAULT_MONITOR_TEST_MODEL (a candidate), else the shipped one, if it exists."""
    path = Path(os.environ.get("FAULT_MONITOR_TEST_MODEL") or default_model_path())
    return path if path.is_file() else None


def monitor_model(tmp_path: Path) -> str:
    """A trained model when there is one; otherwise an untrained one (enough where labels are not judged)."""
    model = trained_model()
    return str(model) if model is not None else str(write_untrained_model(tmp_path / "untrained.pt"))
