"""Sliding windows over fused episode streams, their labels, and the protocol splits.

A window of N1 samples ends at sample e; its label is the target joint's label at e - 1. A
window that straddles a change of label is kept only if the final label covers at least
`min_label_fraction` of it (default 0.25): a window holding 10 ms of a fault is not a
fault example, and counting it either way would be noise. Windows are never copied
until a batch is asked for: `signals` holds each episode's fused streams once, and
`model_input.classifier_input` builds the classifier's view of a batch (per joint, or
with the context of every joint).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fault_monitor.dataset import Dataset
from fault_monitor.fusion import Fusion, fuse
from fault_monitor.labels import HEALTHY
from fault_monitor.model_input import classifier_input

SPLIT_CODES = {"train": 0, "val": 1, "test": 2}
PAPER_SPLIT = (0.7, 0.2, 0.1)


@dataclass
class WindowSet:
    """Windows as indices into shared fused streams."""

    signals: np.ndarray          # (E, J, C, T) float32: the fused streams of every episode
    stream: np.ndarray           # (N,) which episode row of `signals` each window is cut from
    start: np.ndarray            # (N,) first sample of each window
    label: np.ndarray            # (N,) class index 0..9 (class_id - 1)
    episode: np.ndarray          # (N,) episode id
    joint: np.ndarray            # (N,) joint index
    split: np.ndarray            # (N,) 0 train, 1 val, 2 test
    fault_age: np.ndarray        # (N,) samples since the window's label began, at its end
    window: int
    context: bool = False        # the classifier sees every joint (model_input.py)
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stream.shape[0])

    @property
    def channels(self) -> int:
        """Input channels of the classifier."""
        j, c = self.signals.shape[1], self.signals.shape[2]
        return j * c + j if self.context else c

    def subset(self, mask_or_index: np.ndarray) -> "WindowSet":
        pick = lambda a: a[mask_or_index]  # noqa: E731
        return WindowSet(self.signals, pick(self.stream), pick(self.start), pick(self.label), pick(self.episode),
                         pick(self.joint), pick(self.split), pick(self.fault_age), self.window, self.context,
                         dict(self.info))

    def of_split(self, name: str) -> "WindowSet":
        return self.subset(self.split == SPLIT_CODES[name])

    def batch(self, index: np.ndarray | slice | None = None) -> np.ndarray:
        """Materialise the classifier input of windows: (B, C_in, N1) float32."""
        pick = (lambda a: a) if index is None else (lambda a: a[index])  # noqa: E731
        stream, start, joint = pick(self.stream), pick(self.start), pick(self.joint).astype(np.int64)
        offsets = start[:, None] + np.arange(self.window)[None, :]
        if not self.context:  # gather only the target joint
            return self.signals[stream[:, None], joint[:, None], :, offsets].transpose(0, 2, 1).copy()
        fused = self.signals[stream[:, None], :, :, offsets].transpose(0, 2, 3, 1)  # (B, J, C, N1)
        return classifier_input(fused, joint, context=True)


def window_starts(num_samples: int, window: int, hop: int) -> np.ndarray:
    """Start indices of every complete window."""
    if window > num_samples:
        return np.zeros(0, dtype=np.int64)
    return np.arange(0, num_samples - window + 1, hop, dtype=np.int64)


def _label_runs(labels: np.ndarray) -> np.ndarray:
    """For each sample, how many samples (itself included) its label has lasted."""
    age = np.ones(labels.shape[0], dtype=np.int64)
    for i in range(1, labels.shape[0]):
        if labels[i] == labels[i - 1]:
            age[i] = age[i - 1] + 1
    return age


def build_windows(dataset: Dataset, window: int, hop: int, fusion: Fusion, min_label_fraction: float = 0.25,
                  split_seed: int = 0, episodes: list[int] | None = None, context: bool = False) -> WindowSet:
    """Every window of the dataset with its split.

    Generalization datasets carry a split per episode. Paper datasets are split per
    WINDOW at random (70/20/10, seeded by split_seed) exactly as the seed did.
    """
    if window < 8 or hop < 1:
        raise ValueError(f"window {window} and hop {hop} must be >= 8 and >= 1")
    signals, streams, starts, labels, eps, joints, splits, ages = [], [], [], [], [], [], [], []
    wanted = None if episodes is None else set(episodes)
    for record, arrays in dataset.episodes():
        if wanted is not None and record.episode_id not in wanted:
            continue
        fused = fuse(arrays["q_sensor"].T, arrays["q_ref"].T, arrays["tau_meas"].T, fusion)  # (J, C, T)
        n = fused.shape[-1]
        begin = window_starts(n, window, hop)
        if begin.size == 0:
            continue
        end = begin + window - 1
        split = SPLIT_CODES.get(record.split or "", -1)
        stream_id = len(signals)
        signals.append(fused)
        for j in record.window_joints:
            lab = arrays["label"][:, j].astype(np.int64)
            age = _label_runs(lab)
            keep = np.minimum(age[end], window) >= min_label_fraction * window
            k = int(keep.sum())
            streams.append(np.full(k, stream_id, dtype=np.int32))
            starts.append(begin[keep].astype(np.int32))
            labels.append(lab[end[keep]] - 1)
            eps.append(np.full(k, record.episode_id, dtype=np.int32))
            joints.append(np.full(k, j, dtype=np.int8))
            splits.append(np.full(k, split, dtype=np.int8))
            fault = lab[end[keep]] != HEALTHY.class_id
            ages.append(np.where(fault, age[end[keep]], -1).astype(np.int32))
    if not signals:
        raise ValueError(f"{dataset.root}: no complete window of {window} samples")
    length = max(s.shape[-1] for s in signals)
    stacked = np.zeros((len(signals), *signals[0].shape[:2], length), dtype=np.float32)
    for i, s in enumerate(signals):
        stacked[i, ..., : s.shape[-1]] = s
    ws = WindowSet(stacked, np.concatenate(streams), np.concatenate(starts), np.concatenate(labels),
                   np.concatenate(eps), np.concatenate(joints), np.concatenate(splits), np.concatenate(ages),
                   window, context, {"protocol": dataset.protocol, "hop": hop,
                                     "min_label_fraction": min_label_fraction})
    if dataset.protocol == "paper":
        rng = np.random.default_rng(split_seed)
        order = rng.permutation(len(ws))
        n_train = int(round(PAPER_SPLIT[0] * len(ws)))
        n_val = int(round(PAPER_SPLIT[1] * len(ws)))
        ws.split[order[:n_train]] = 0
        ws.split[order[n_train:n_train + n_val]] = 1
        ws.split[order[n_train + n_val:]] = 2
        ws.info["split"] = f"random over windows 70/20/10 (seed {split_seed})"
    else:
        ws.info["split"] = "by episode (dataset split)"
    return ws
