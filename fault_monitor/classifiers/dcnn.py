"""The seed paper's deep 1-D CNN (Pan, Qu & Peng 2021, Table 4), in plain PyTorch.

Six blocks Conv1d -> BatchNorm -> ReLU -> MaxPool(2, 2):
  block 1: kernel 32, 8 filters, stride 4 (a wide first kernel, as in WDCNN)
  blocks 2-6: kernel 3, stride 1, filters 16, 32, 64, 128, 128
then dropout 0.5, a fully connected layer of 100 units, and 10 outputs (softmax
cross-entropy in training). Convolutions are 'same'-padded so every N1 that is a
multiple of 256 halves cleanly through the six pools (N1 / 256 positions x 128 filters
reach the classifier head). Input normalisation (training-set centre and scale per
channel, then a signed log, asinh, that keeps faults spanning four decades of amplitude in
range) is part of the module, so a saved state_dict carries it.
"""

from __future__ import annotations

import torch
from torch import nn

BLOCK_FILTERS = (8, 16, 32, 64, 128, 128)
FIRST_KERNEL, FIRST_STRIDE = 32, 4
KERNEL = 3
FC_UNITS = 100
DROPOUT = 0.5


def conv_block(in_channels: int, out_channels: int, kernel: int, stride: int) -> nn.Sequential:
    padding = (kernel - stride) // 2 if stride > 1 else kernel // 2
    return nn.Sequential(
        nn.Conv1d(in_channels, out_channels, kernel, stride=stride, padding=padding),
        nn.BatchNorm1d(out_channels),
        nn.ReLU(inplace=True),
        nn.MaxPool1d(2, 2),
    )


class DCNN(nn.Module):
    def __init__(self, window: int, in_channels: int = 1, num_classes: int = 10) -> None:
        super().__init__()
        if window < 256 or window % 256:
            raise ValueError(f"DCNN window N1 must be a positive multiple of 256, got {window}")
        self.window = window
        self.in_channels = in_channels
        self.compress = True
        self.register_buffer("mean", torch.zeros(in_channels))
        self.register_buffer("std", torch.ones(in_channels))
        layers, channels = [], in_channels
        for i, filters in enumerate(BLOCK_FILTERS):
            kernel, stride = (FIRST_KERNEL, FIRST_STRIDE) if i == 0 else (KERNEL, 1)
            layers.append(conv_block(channels, filters, kernel, stride))
            channels = filters
        self.features = nn.Sequential(*layers)
        self.feature_size = BLOCK_FILTERS[-1] * (window // 256)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Dropout(DROPOUT),
            nn.Linear(self.feature_size, FC_UNITS),
            nn.ReLU(inplace=True),
            nn.Linear(FC_UNITS, num_classes),
        )

    def set_normalisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map raw windows x (B, C, N1) to logits (B, outputs)."""
        x = (x - self.mean[None, :, None]) / self.std[None, :, None]
        if self.compress:
            # asinh(x) = sign(x) log(|x| + sqrt(x^2 + 1)): 4x faster than torch.asinh on CPU,
            # equal to 1e-6 over the normalised range (|x| < 1e7). A product with sign(x), not
            # copysign: the same values, and the ONNX exporter has no copysign.
            x = torch.log(x.abs() + torch.sqrt(x * x + 1.0)) * torch.sign(x)
        return self.head(self.features(x))

    def block_shapes(self, batch: int = 1) -> list[tuple[int, ...]]:
        """Output shape of every block for this N1 (documentation and tests)."""
        x = torch.zeros(batch, self.in_channels, self.window)
        shapes = []
        with torch.no_grad():
            for block in self.features:
                x = block(x)
                shapes.append(tuple(x.shape))
        return shapes
