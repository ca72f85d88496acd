"""LSTM baseline (the seed paper's "LTMN"): a two-layer LSTM over the downsampled window.

A recurrent network over 1000+ steps is slow on a CPU and forgets the start of the
window; averaging blocks of N1/64 samples gives a 64-step sequence (16 ms per step at
N1 = 1024), far above the bandwidth of the faults' signatures (offsets, gains, a frozen
or limp joint). The last step's hidden state of the top layer feeds the classifier.
"""

from __future__ import annotations

import torch
from torch import nn

from fault_monitor.classifiers.base import Conditioned, TorchWindowClassifier, downsample_factor
from fault_monitor.labels import NUM_CLASSES

SEQUENCE_LENGTH = 64
HIDDEN = 64
LAYERS = 2


class _LSTMBody(nn.Module):
    def __init__(self, channels: int, window: int) -> None:
        super().__init__()
        factor = downsample_factor(window, SEQUENCE_LENGTH)
        self.pool = nn.AvgPool1d(factor, factor)
        self.lstm = nn.LSTM(channels, HIDDEN, num_layers=LAYERS, batch_first=True)
        self.head = nn.Linear(HIDDEN, NUM_CLASSES)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        sequence = self.pool(x).transpose(1, 2)          # (B, steps, C)
        _, (hidden, _) = self.lstm(sequence)
        return self.head(hidden[-1])


class LSTMMethod(TorchWindowClassifier):
    name = "LSTM"

    def build(self, channels: int, window: int) -> nn.Module:
        return Conditioned(channels, _LSTMBody(channels, window))
