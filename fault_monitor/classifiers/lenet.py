"""CNN baseline in the style of LeNet-5, in one dimension.

LeNet-5: two convolution + subsampling stages (6 and 16 filters, kernel 5) and three
fully connected layers (120, 84, 10). LeNet's 2x2 subsampling was sized for 32x32
images; on windows of N1 = 256..2048 samples the pools are 4 wide so that the flattened
feature map stays near N1 / 16 x 16 values. No batch normalisation (LeNet had none):
what separates it from the DCNN is depth, normalisation and the wide strided first kernel.
"""

from __future__ import annotations

from torch import nn

from fault_monitor.classifiers.base import Conditioned, TorchWindowClassifier
from fault_monitor.labels import NUM_CLASSES

FILTERS = (6, 16)
KERNEL = 5
POOL = 4
FC = (120, 84)


class LeNetMethod(TorchWindowClassifier):
    name = "LeNet-5"

    def build(self, channels: int, window: int) -> nn.Module:
        length = ((window - KERNEL + 1) // POOL - KERNEL + 1) // POOL
        return Conditioned(channels, nn.Sequential(
            nn.Conv1d(channels, FILTERS[0], KERNEL), nn.ReLU(inplace=True), nn.MaxPool1d(POOL, POOL),
            nn.Conv1d(FILTERS[0], FILTERS[1], KERNEL), nn.ReLU(inplace=True), nn.MaxPool1d(POOL, POOL),
            nn.Flatten(),
            nn.Linear(FILTERS[1] * length, FC[0]), nn.ReLU(inplace=True),
            nn.Linear(FC[0], FC[1]), nn.ReLU(inplace=True),
            nn.Linear(FC[1], NUM_CLASSES),
        ))
