"""Training loop shared by every torch classifier.

Adam, per-epoch exponential LR decay, L2 regularisation, early stopping on the validation
split, fixed seeds, CPU only.

Each epoch draws a class-balanced sample of the training windows (at most
`max_per_class` per class, fresh every epoch): healthy windows outnumber each fault by
~50:1 in the generalization protocol, and an unbalanced loss would learn "healthy".
"""

from __future__ import annotations

import copy
import math
import random
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from fault_monitor.labels import NUM_CLASSES
from fault_monitor.windows import WindowSet


class TrainConfigError(ValueError):
    """A training setting that cannot work: `setting` names the field, the message what it must be."""

    def __init__(self, setting: str, requirement: str) -> None:
        super().__init__(f"{setting} {requirement}")
        self.setting, self.requirement = setting, requirement


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 40
    batch_size: int = 128
    lr: float = 1e-3
    lr_decay: float = 0.95          # multiplied into the learning rate after every epoch
    weight_decay: float = 1e-4      # L2 on the weights (Adam's weight_decay term)
    patience: int = 8               # epochs without a better validation loss before stopping
    max_per_class: int = 3000       # training windows per class and epoch
    seed: int = 0
    threads: int = 2
    progress: bool = True
    # Per-step decay of an exponential moving average of the weights (0: none, the raw weights).
    # Validated and kept is the average: one epoch's weights are a noisy draw (the paper protocol's
    # validation loss jumps 5x between epochs), and the best of such draws picked one seed's epoch 2.
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        # refused here, not deep in the loop: epochs 0 saved an untrained model, max_per_class 0
        # divided by zero, threads 0 was torch's RuntimeError
        for name in ("epochs", "batch_size", "patience", "max_per_class", "threads"):
            if getattr(self, name) < 1:
                raise TrainConfigError(name, f"must be >= 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise TrainConfigError("seed", f"must be >= 0, got {self.seed}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise TrainConfigError("lr", f"must be a finite number > 0, got {self.lr}")
        if not 0 < self.lr_decay <= 1:   # NaN fails too
            raise TrainConfigError("lr_decay", f"must lie in (0, 1], got {self.lr_decay}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise TrainConfigError("weight_decay", f"must be a finite number >= 0, got {self.weight_decay}")
        if not 0 <= self.ema_decay < 1:   # NaN fails too
            raise TrainConfigError("ema_decay", f"must lie in [0, 1), got {self.ema_decay}")

    def to_dict(self) -> dict:
        """Return the recipe as recorded (metadata, comparison cache keys); ema_decay only when used.

        Without the average the dict is the one every earlier model and cached run recorded.
        """
        out = asdict(self)
        if not self.ema_decay:
            del out["ema_decay"]
        return out


@dataclass
class History:
    epochs: list[dict] = field(default_factory=list)
    best_epoch: int = -1
    stopped_early: bool = False
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def untrained_network(build: Callable[[], nn.Module], train: WindowSet, seed: int) -> nn.Module:
    """Build a network whose initial weights are drawn from `seed`, normalised by the training split.

    torch seeds its generator at random in every process, so a network built before `fit` seeds it
    would start from different weights on every run of the same command. `build()` returns a module
    with `set_normalisation(centre, scale)` (DCNN, or classifiers.base.Conditioned).
    """
    seed_everything(seed)
    network = build()
    centre, scale = normalisation(train, seed=seed)
    network.set_normalisation(centre, scale)
    return network


def balanced_epoch(labels: np.ndarray, max_per_class: int, rng: np.random.Generator) -> np.ndarray:
    """Return the indices of one epoch: up to max_per_class windows of every class, shuffled."""
    picks = []
    for c in range(NUM_CLASSES):
        idx = np.flatnonzero(labels == c)
        if idx.size > max_per_class:
            idx = rng.choice(idx, max_per_class, replace=False)
        picks.append(idx)
    out = np.concatenate(picks)
    rng.shuffle(out)
    return out


def predict_logits(model: nn.Module, windows: WindowSet, batch_size: int = 512) -> np.ndarray:
    model.eval()
    out = np.empty((len(windows), NUM_CLASSES), dtype=np.float32)
    with torch.inference_mode():
        for s in range(0, len(windows), batch_size):
            idx = np.arange(s, min(s + batch_size, len(windows)))
            out[idx] = model(torch.from_numpy(windows.batch(idx))).numpy()
    return out


def _evaluate(model: nn.Module, windows: WindowSet, index: np.ndarray, batch_size: int) -> tuple[float, float]:
    logits = predict_logits(model, windows.subset(index), batch_size)
    labels = torch.from_numpy(windows.label[index])
    loss = nn.functional.cross_entropy(torch.from_numpy(logits), labels).item()
    return loss, float((logits.argmax(1) == windows.label[index]).mean())


def average_into(average: nn.Module, model: nn.Module, decay: float) -> None:
    """Move `average`'s state (weights and batch-norm statistics) a share 1 - decay towards `model`'s."""
    with torch.no_grad():
        current = model.state_dict()
        for name, value in average.state_dict().items():
            if value.is_floating_point():
                value.lerp_(current[name], 1.0 - decay)
            else:   # batch norm's step counter
                value.copy_(current[name])


def ema_decay_at(step: int, decay: float) -> float:
    """Return the average's decay after `step` optimiser steps: short at first, so the random start fades fast."""
    return min(decay, (1.0 + step) / (10.0 + step))


def fit(model: nn.Module, train: WindowSet, val: WindowSet, config: TrainConfig) -> History:
    """Train `model` in place (its best-validation-loss weights are restored at the end).

    With `config.ema_decay` the weights validated, and restored at the end, are the moving
    average of the trained ones (`average_into`), not the trained ones themselves.
    """
    seed_everything(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.ExponentialLR(optimiser, gamma=config.lr_decay)
    # A fixed, balanced validation sample keeps each epoch's evaluation cheap and comparable.
    val_index = balanced_epoch(val.label, max(200, config.max_per_class // 3), np.random.default_rng(config.seed + 1))
    history = History()
    best_loss, best_state, stale = float("inf"), copy.deepcopy(model.state_dict()), 0
    average = copy.deepcopy(model) if config.ema_decay else None
    scored = average if average is not None else model
    steps = 0
    start = time.perf_counter()
    for epoch in range(config.epochs):
        model.train()
        order = balanced_epoch(train.label, config.max_per_class, rng)
        total, correct, loss_sum = 0, 0, 0.0
        bar = tqdm(range(0, len(order), config.batch_size), desc=f"epoch {epoch + 1}/{config.epochs}",
                   leave=False, disable=not config.progress)
        for s in bar:
            idx = order[s: s + config.batch_size]
            x = torch.from_numpy(train.batch(idx))
            y = torch.from_numpy(train.label[idx])
            optimiser.zero_grad(set_to_none=True)
            logits = model(x)
            loss = nn.functional.cross_entropy(logits, y)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"training diverged at epoch {epoch + 1} (loss {loss.item()}); "
                                         f"lower the learning rate (now {schedule.get_last_lr()[0]:g})")
            loss.backward()
            optimiser.step()
            if average is not None:
                steps += 1
                average_into(average, model, ema_decay_at(steps, config.ema_decay))
            total += len(idx)
            correct += int((logits.argmax(1) == y).sum())
            loss_sum += loss.item() * len(idx)
            bar.set_postfix(loss=f"{loss_sum / total:.4f}", acc=f"{correct / total:.4f}")
        val_loss, val_acc = _evaluate(scored, val, val_index, 512)
        record = {"epoch": epoch + 1, "lr": schedule.get_last_lr()[0], "train_loss": loss_sum / total,
                  "train_acc": correct / total, "val_loss": val_loss, "val_acc": val_acc,
                  "seconds": time.perf_counter() - start}
        history.epochs.append(record)
        if config.progress:
            tqdm.write(f"epoch {epoch + 1:3d}  lr {record['lr']:.2e}  train loss {record['train_loss']:.4f} "
                       f"acc {record['train_acc']:.4f}  val loss {val_loss:.4f} acc {val_acc:.4f}")
        schedule.step()
        if val_loss < best_loss - 1e-4:
            best_loss, best_state, stale = val_loss, copy.deepcopy(scored.state_dict()), 0
            history.best_epoch = epoch + 1
        else:
            stale += 1
            if stale >= config.patience:
                history.stopped_early = True
                break
    model.load_state_dict(best_state)
    history.seconds = time.perf_counter() - start
    return history


def normalisation(train: WindowSet, sample: int = 4000, seed: int = 0, robust: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel centre and scale over a random sample of training windows.

    robust: median and 1.4826 x median absolute deviation (the std of a normal), which
    measures the signal in units of its ordinary spread; mean and std otherwise.
    """
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(train), min(sample, len(train)), replace=False)
    x = train.batch(idx).transpose(1, 0, 2).reshape(train.channels, -1)
    if robust:
        centre = np.median(x, axis=1)
        scale = 1.4826 * np.median(np.abs(x - centre[:, None]), axis=1)
    else:
        centre, scale = x.mean(axis=1), x.std(axis=1)
    scale = np.maximum(scale, 1e-9)
    indicators = train.spec.indicator_channels  # one-hot and flag channels pass through unchanged
    centre[indicators], scale[indicators] = 0.0, 1.0
    return centre.astype(np.float32), scale.astype(np.float32)
