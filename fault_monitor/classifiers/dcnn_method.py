"""The seed paper's DCNN (classifiers/dcnn.py) behind the comparison's interface.

The network, its input conditioning (median/MAD normalisation from the training split,
then asinh, held as buffers inside the module) and the training loop are exactly those of
`fault_monitor.train`, so the comparison's DCNN is the shipped model's recipe, and its
`module` can be written with `model_io.save_model` and run by the monitor's pipeline.
"""

from __future__ import annotations

from torch import nn

from fault_monitor.classifiers.base import TorchWindowClassifier
from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.labels import NUM_CLASSES


class DCNNMethod(TorchWindowClassifier):
    name = "DCNN"

    def build(self, channels: int, window: int) -> nn.Module:
        return DCNN(window, channels, NUM_CLASSES)  # set_normalisation accepts numpy arrays
