"""Window classifiers behind one interface (`base.WindowClassifier`), one file each.

The registry below is the entry point: the method comparison, the window sweep and
tests look methods up by name here.

    svm.py          scikit-learn SVC on simple per-channel features
    mlp.py          ANN: a fully connected network on the downsampled window
    lenet.py        LeNet-5-style 1-D CNN
    lstm.py         LSTM on the downsampled sequence
    dcnn_method.py  the seed paper's DCNN (dcnn.py), the shipped architecture
    ensemble.py     several trained networks as one module (the mean of their log-probabilities):
                    a model file's `members` (tools/ensemble_models.py), not a method of its own
"""

from __future__ import annotations

from fault_monitor.classifiers.base import WindowClassifier
from fault_monitor.classifiers.dcnn_method import DCNNMethod
from fault_monitor.classifiers.lenet import LeNetMethod
from fault_monitor.classifiers.lstm import LSTMMethod
from fault_monitor.classifiers.mlp import MLPMethod
from fault_monitor.classifiers.svm import SVMMethod

METHODS: dict[str, type[WindowClassifier]] = {
    "SVM": SVMMethod, "ANN": MLPMethod, "LeNet-5": LeNetMethod, "LSTM": LSTMMethod, "DCNN": DCNNMethod}
