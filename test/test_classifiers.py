"""The comparison's classifiers (fault_monitor/classifiers).

The interface, and that every method really learns, on a tiny simulated dataset; the DCNN's block
shapes for each N1.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from fault_monitor.classifiers.base import WindowClassifier
from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.classifiers.dcnn_method import DCNNMethod
from fault_monitor.classifiers.lenet import LeNetMethod
from fault_monitor.classifiers.lstm import LSTMMethod
from fault_monitor.classifiers.mlp import MLPMethod
from fault_monitor.classifiers.svm import SVMMethod
from fault_monitor.dataset import Dataset, append_index, write_episode, write_header
from fault_monitor.model_input import InputSpec
from fault_monitor.labels import NUM_CLASSES
from fault_monitor.training import TrainConfig, average_into, ema_decay_at
from fault_monitor.windows import WindowSet, build_windows
from sim_joint.generate_dataset import simulate
from sim_joint.protocols import paper_episodes
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import STREAMS

WINDOW = 256
CHANCE = 1.0 / NUM_CLASSES
# Two epochs on ~3000 training windows: far from converged, but a method that learns
# anything is well above 10 % (measured 0.38-0.67); 0.3 is three times chance, and with
# ~440 test windows chance would reach it with a probability far below 1e-9.
BEATS_CHANCE = 0.3
# One thread: on a shared 2-core machine two OpenMP threads spin-wait and run 10x slower.
TWO_EPOCHS = TrainConfig(epochs=2, batch_size=32, patience=2, max_per_class=1000, seed=0, threads=1, progress=False)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Dataset:
    """Simulate the paper protocol's 10 conditions on the two gravity-loaded joints (upper arm, forearm).

    Shortened to 2 s: 20 episodes, a few seconds of simulation instead of the minute a full 8 s
    protocol takes (the split is the paper's random one: the test only checks that learning happens).
    """
    root = Path(tmp_path_factory.mktemp("tiny_paper"))
    write_header(root, "paper", 5, JOINT_NAMES, STREAMS, {"num_episodes": 20})
    for spec in paper_episodes(seed=5):
        if spec.window_joints[0] in (1, 2):
            spec = replace(spec, duration_s=2.0)
            append_index(root, write_episode(root, spec.to_dict(), simulate(spec)))
    return Dataset(root)


@pytest.fixture(scope="module")
def tiny_windows(tiny_dataset) -> WindowSet:
    """Build windows with the shipped input: the residual front end with the context of every joint, hop 8."""
    return build_windows(tiny_dataset, WINDOW, 8, InputSpec(), split_seed=0, workers=1)


METHODS = {
    "SVM": lambda: SVMMethod(max_per_class=120, val_per_class=40, c_grid=(10.0,)),
    "ANN": lambda: MLPMethod(TWO_EPOCHS),
    "LeNet-5": lambda: LeNetMethod(TWO_EPOCHS),
    "LSTM": lambda: LSTMMethod(TWO_EPOCHS),
    "DCNN": lambda: DCNNMethod(TWO_EPOCHS),
}


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_fits_a_tiny_dataset_and_beats_chance(tiny_windows, name):
    train, val, test = (tiny_windows.of_split(s) for s in ("train", "val", "test"))
    method: WindowClassifier = METHODS[name]()
    assert method.name == name
    info = method.fit(train, val, seed=0)
    assert info["seconds"] > 0
    probabilities = method.predict_windows(test)
    accuracy = float((probabilities.argmax(1) == test.label).mean())
    assert accuracy > BEATS_CHANCE, f"{name}: test accuracy {accuracy:.3f} after 2 epochs (chance {CHANCE})"
    # the interface: (B, 10) probabilities, rows summing to 1, also for the monitor's batch of 6
    six = method.predict_proba(test.batch(np.arange(6)))
    assert six.shape == (6, NUM_CLASSES) and six.dtype == np.float32
    assert np.all(six >= 0) and np.allclose(six.sum(axis=1), 1.0, atol=1e-5)


def test_dcnn_learns_from_the_seed_papers_input_too(tiny_dataset):
    """The seed paper's Eq. 12 two-channel input, per joint: the comparison's old input."""
    windows = build_windows(tiny_dataset, WINDOW, 8, InputSpec(kind="two_channel", context=False), split_seed=0,
                            workers=1)
    train, val, test = (windows.of_split(s) for s in ("train", "val", "test"))
    method = DCNNMethod(TWO_EPOCHS)
    info = method.fit(train, val, seed=1)
    assert info["epochs_run"] == 2
    accuracy = float((method.predict_windows(test).argmax(1) == test.label).mean())
    assert accuracy > BEATS_CHANCE, f"DCNN on Eq. 12: {accuracy:.3f} after 2 epochs"


@pytest.mark.parametrize("window", [256, 512, 1024, 2048])
def test_dcnn_block_output_shapes_for_each_window(window):
    """Block 1 (kernel 32, stride 4, pool 2) divides N1 by 8, every later pool by 2.

    N1 / 256 positions x 128 filters reach the head.
    """
    shapes = DCNN(window, in_channels=18).block_shapes(batch=2)
    assert shapes == [(2, 8, window // 8), (2, 16, window // 16), (2, 32, window // 32),
                      (2, 64, window // 64), (2, 128, window // 128), (2, 128, window // 256)]
    assert DCNN(window).feature_size == 128 * (window // 256)


def test_the_same_training_command_gives_the_same_network(tiny_dataset, tmp_path):
    """`train` with the same data and seed twice: one network (torch seeds its own generator at random per process).

    The shipped recipe built the DCNN before `fit` seeded torch, so its initial weights were drawn from that
    unseeded generator: three runs of one `train` command on the 1 600 episodes gave three networks (README,
    "Twice the episodes"). Two runs in one process reproduce it: the second drew its weights where the first
    run's training had left the generator.
    """
    from fault_monitor.train import train_dcnn

    config = replace(TWO_EPOCHS, epochs=1)
    # one file name: torch.save writes it into the archive, and the model id is the file's hash
    first = train_dcnn(tiny_dataset.root, tmp_path / "a" / "m.pt", window=WINDOW, hop=8, config=config)
    second = train_dcnn(tiny_dataset.root, tmp_path / "b" / "m.pt", window=WINDOW, hop=8, config=config)
    assert first["model_id"] == second["model_id"]
    other_seed = train_dcnn(tiny_dataset.root, tmp_path / "c" / "m.pt", window=WINDOW, hop=8,
                            config=replace(config, seed=1))
    assert other_seed["model_id"] != first["model_id"]


def test_the_weight_average_moves_each_state_entry_its_share_and_forgets_the_start_fast():
    average, trained = nn.BatchNorm1d(2), nn.BatchNorm1d(2)
    with torch.no_grad():
        average.weight.fill_(0.0)
        trained.weight.fill_(1.0)
        trained.running_mean.fill_(4.0)
    trained.num_batches_tracked.fill_(7)
    average_into(average, trained, 0.75)
    assert torch.allclose(average.weight, torch.full((2,), 0.25))        # weights: a quarter of the way
    assert torch.allclose(average.running_mean, torch.full((2,), 1.0))   # batch-norm statistics too
    assert int(average.num_batches_tracked) == 7                          # the step counter is copied
    assert ema_decay_at(1, 0.995) == pytest.approx(2 / 11) and ema_decay_at(10_000, 0.995) == 0.995


def test_with_the_weight_average_the_dcnn_keeps_the_average_and_still_learns(tiny_windows):
    train, val, test = (tiny_windows.of_split(s) for s in ("train", "val", "test"))
    raw, averaged = DCNNMethod(TWO_EPOCHS), DCNNMethod(replace(TWO_EPOCHS, ema_decay=0.9))
    raw.fit(train, val, seed=0)
    averaged.fit(train, val, seed=0)
    # the same seed draws the same batches: only the weights kept differ
    assert not np.allclose(raw.predict_windows(test), averaged.predict_windows(test))
    accuracy = float((averaged.predict_windows(test).argmax(1) == test.label).mean())
    assert accuracy > BEATS_CHANCE, f"DCNN with the weight average: {accuracy:.3f} after 2 epochs"
