"""The interface of every window classifier in the method comparison.

One small class per method, one file each (the layout of hfawaz/dl-4-tsc):

    svm.py          scikit-learn SVC on simple per-channel features
    mlp.py          ANN: a fully connected network on the downsampled window
    lenet.py        LeNet-5-style 1-D CNN
    lstm.py         LSTM on the downsampled sequence
    dcnn_method.py  the seed paper's DCNN (classifiers/dcnn.py), the shipped architecture

Every method sees exactly the classifier input the monitor uses (`WindowSet.batch`:
(B, C_in, N1) fused windows from `fusion.fuse` and `model_input.classifier_input`), trains
on the same train/validation windows and is scored on the same test windows; torch
methods share `fault_monitor.training.fit` (one training loop, one set of defaults) and
the DCNN's input conditioning (robust per-channel normalisation, then asinh), so a
difference in the comparison is a difference of architecture, not of preprocessing.
No ROS imports.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from fault_monitor.labels import NUM_CLASSES
from fault_monitor.training import TrainConfig, fit, untrained_network
from fault_monitor.windows import WindowSet


class WindowClassifier(ABC):
    """A classifier of fused windows (B, C_in, N1) into the 10 labels."""

    name: str = "base"

    @abstractmethod
    def fit(self, train: WindowSet, val: WindowSet, seed: int) -> dict:
        """Train on `train`, select/stop on `val`; returns what happened (seconds, epochs, ...)."""

    @abstractmethod
    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """(B, C_in, N1) float32 windows -> (B, 10) class probabilities (rows sum to 1)."""

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.predict_proba(x).argmax(axis=1)

    def predict_windows(self, windows: WindowSet, batch_size: int = 512) -> np.ndarray:
        """Probabilities of every window of a WindowSet, materialised batch by batch."""
        out = np.empty((len(windows), NUM_CLASSES), dtype=np.float32)
        for s in range(0, len(windows), batch_size):
            idx = np.arange(s, min(s + batch_size, len(windows)))
            out[idx] = self.predict_proba(windows.batch(idx))
        return out


class InputConditioning(nn.Module):
    """(x - centre) / scale per channel, then asinh: the DCNN's own input step (classifiers/dcnn.py).

    Given to every other torch method so all see the same input. The statistics are buffers,
    so they travel with the state_dict.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.register_buffer("centre", torch.zeros(channels))
        self.register_buffer("scale", torch.ones(channels))

    def set(self, centre: np.ndarray, scale: np.ndarray) -> None:
        self.centre.copy_(torch.as_tensor(centre, dtype=torch.float32))
        self.scale.copy_(torch.as_tensor(scale, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.asinh((x - self.centre[None, :, None]) / self.scale[None, :, None])


class Conditioned(nn.Module):
    """InputConditioning followed by a method's network."""

    def __init__(self, channels: int, body: nn.Module) -> None:
        super().__init__()
        self.conditioning = InputConditioning(channels)
        self.body = body

    def set_normalisation(self, centre: np.ndarray, scale: np.ndarray) -> None:
        self.conditioning.set(centre, scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(self.conditioning(x))


def downsample_factor(window: int, target_length: int) -> int:
    """Integer pooling factor that brings N1 down to about target_length samples."""
    return max(1, window // target_length)


class TorchWindowClassifier(WindowClassifier):
    """A torch network trained with `fault_monitor.training.fit`.

    Subclasses give `build(channels, window)`, a module that accepts RAW fused windows and
    has a `set_normalisation(centre, scale)` method (DCNN, or `Conditioned`).
    """

    def __init__(self, config: TrainConfig | None = None) -> None:
        self.config = config or TrainConfig(progress=False)
        self.module: nn.Module | None = None

    @abstractmethod
    def build(self, channels: int, window: int) -> nn.Module:
        """Build the untrained network for this input size."""

    def fit(self, train: WindowSet, val: WindowSet, seed: int) -> dict:
        config = replace(self.config, seed=seed)
        self.module = untrained_network(lambda: self.build(train.channels, train.window), train, seed)
        history = fit(self.module, train, val, config)
        self.module.eval()
        return {"seconds": history.seconds, "epochs_run": len(history.epochs), "best_epoch": history.best_epoch,
                "stopped_early": history.stopped_early, "history": history.epochs,
                "parameters": int(sum(p.numel() for p in self.module.parameters())), "config": config.to_dict()}

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        if self.module is None:
            raise RuntimeError(f"{self.name}: predict_proba before fit")
        self.module.eval()
        with torch.inference_mode():
            logits = self.module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)))
            return torch.softmax(logits, dim=1).numpy()
