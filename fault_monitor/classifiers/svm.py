"""SVM baseline: scikit-learn's RBF-kernel SVC on simple per-channel features.

An SVC's training cost grows with the square of the number of samples or worse, so it
trains on a class-balanced subsample of the training windows (`max_per_class`, 500 by
default: 5000 windows) and on features, not on the raw N1 samples. Per signal channel,
after the DCNN's input conditioning (robust normalisation, asinh): mean, standard
deviation, minimum, maximum, mean absolute first difference, and the window averaged
over 16 equal segments (its coarse shape); the one-hot target channels of the context
layout enter as their value. Features are standardised; C is chosen from `c_grid` by the
accuracy on a balanced validation sample, gamma is scikit-learn's "scale".

predict_proba: a softmax over the one-vs-rest decision values. It ranks classes like the
SVC does but is not calibrated (Platt scaling would cost five more fits).
"""

from __future__ import annotations

import time

import numpy as np
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from fault_monitor.classifiers.base import WindowClassifier
from fault_monitor.labels import NUM_CLASSES
from fault_monitor.training import balanced_epoch, normalisation
from fault_monitor.windows import WindowSet

SEGMENTS = 16


class SVMMethod(WindowClassifier):
    name = "SVM"

    def __init__(self, max_per_class: int = 500, val_per_class: int = 200,
                 c_grid: tuple[float, ...] = (1.0, 10.0, 100.0)) -> None:
        self.max_per_class = max_per_class
        self.val_per_class = val_per_class
        self.c_grid = c_grid
        self.centre: np.ndarray | None = None
        self.scale: np.ndarray | None = None
        self.onehot_channels = 0
        self.scaler: StandardScaler | None = None
        self.svc: SVC | None = None

    def features(self, x: np.ndarray) -> np.ndarray:
        """(B, C, N1) raw fused windows -> (B, F) features."""
        z = np.arcsinh((x - self.centre[None, :, None]) / self.scale[None, :, None])
        signal = z[:, : z.shape[1] - self.onehot_channels]
        b, c, n = signal.shape
        segments = signal[:, :, : n - n % SEGMENTS].reshape(b, c, SEGMENTS, -1).mean(axis=3)
        parts = [signal.mean(2), signal.std(2), signal.min(2), signal.max(2),
                 np.abs(np.diff(signal, axis=2)).mean(2), segments.reshape(b, -1)]
        if self.onehot_channels:
            parts.append(z[:, c:, 0])
        return np.concatenate(parts, axis=1).astype(np.float32)

    def fit(self, train: WindowSet, val: WindowSet, seed: int) -> dict:
        start = time.perf_counter()
        rng = np.random.default_rng(seed)
        self.centre, self.scale = normalisation(train, seed=seed)
        self.onehot_channels = len(train.spec.indicator_channels)  # the last channels: one-hot, flag
        train_idx = np.sort(balanced_epoch(train.label, self.max_per_class, rng))
        val_idx = np.sort(balanced_epoch(val.label, self.val_per_class, np.random.default_rng(seed + 1)))
        x_train, y_train = self.features(train.batch(train_idx)), train.label[train_idx]
        x_val, y_val = self.features(val.batch(val_idx)), val.label[val_idx]
        self.scaler = StandardScaler().fit(x_train)
        x_train, x_val = self.scaler.transform(x_train), self.scaler.transform(x_val)
        scores = {}
        best = None
        for c in self.c_grid:
            svc = SVC(C=c, kernel="rbf", gamma="scale", decision_function_shape="ovr", random_state=seed)
            svc.fit(x_train, y_train)
            scores[c] = float((svc.predict(x_val) == y_val).mean())
            if best is None or scores[c] > scores[best[0]]:
                best = (c, svc)
        self.svc = best[1]
        return {"seconds": time.perf_counter() - start, "training_windows": int(len(train_idx)),
                "features": int(x_train.shape[1]), "C": best[0], "val_accuracy_by_C": scores,
                "support_vectors": int(self.svc.support_vectors_.shape[0])}

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        if self.svc is None:
            raise RuntimeError("SVM: predict_proba before fit")
        scores = self.svc.decision_function(self.scaler.transform(self.features(x)))
        if scores.ndim == 1:  # two classes only (tiny data): one signed score
            scores = np.stack([-scores, scores], axis=1)
        full = np.full((scores.shape[0], NUM_CLASSES), -np.inf)
        full[:, self.svc.classes_] = scores   # a class absent from training gets probability 0
        full -= full.max(axis=1, keepdims=True)
        p = np.exp(full)
        return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)
