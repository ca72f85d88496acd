"""ANN baseline: a fully connected network on the window downsampled to 128 samples per channel.

The seed paper compares against an "ANN" without giving its layout; two hidden layers
(256, 128) with dropout is the usual shallow baseline. Averaging blocks of N1/128 samples
before the first layer keeps the weight count independent of N1 and removes sample noise
that a dense layer would otherwise have to learn to ignore.
"""

from __future__ import annotations

from torch import nn

from fault_monitor.classifiers.base import Conditioned, TorchWindowClassifier, downsample_factor
from fault_monitor.labels import NUM_CLASSES

DOWNSAMPLED_LENGTH = 128
HIDDEN = (256, 128)
DROPOUT = 0.3


class MLPMethod(TorchWindowClassifier):
    name = "ANN"

    def build(self, channels: int, window: int) -> nn.Module:
        factor = downsample_factor(window, DOWNSAMPLED_LENGTH)
        features = channels * (window // factor)
        return Conditioned(channels, nn.Sequential(
            nn.AvgPool1d(factor, factor),
            nn.Flatten(),
            nn.Linear(features, HIDDEN[0]), nn.ReLU(inplace=True), nn.Dropout(DROPOUT),
            nn.Linear(HIDDEN[0], HIDDEN[1]), nn.ReLU(inplace=True), nn.Dropout(DROPOUT),
            nn.Linear(HIDDEN[1], NUM_CLASSES),
        ))
