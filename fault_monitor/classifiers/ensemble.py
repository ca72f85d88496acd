"""Several trained networks as one classifier: the mean of their log-probabilities.

Networks trained from different seeds err on different windows. The mean of their
log-probabilities (the normalised geometric mean of their softmax outputs) takes the place of
one network's logits everywhere: the operating point is added to it, its softmax is the
label's probability, and it exports to ONNX. A model file holding an ensemble (metadata
`members`, tools/ensemble_models.py) is therefore loaded and run by the monitor, replay and
evaluate like any other.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class Ensemble(nn.Module):
    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        self.members = nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([member(x).log_softmax(dim=-1) for member in self.members]).mean(dim=0)
