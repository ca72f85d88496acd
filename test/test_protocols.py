"""Data protocols: the paper protocol's counts and the generalization protocol's episode split."""

import numpy as np
import pytest

from fault_monitor.dataset import Dataset
from fault_monitor.fusion import Fusion
from fault_monitor.labels import CODES
from fault_monitor.windows import build_windows
from sim_joint.generate_dataset import generate
from sim_joint.protocols import (PAPER_HOP, generalization_episodes, paper_episodes, paper_windows_per_condition)


def test_paper_protocol_has_one_8s_condition_per_label_and_joint():
    specs = paper_episodes(seed=0)
    assert len(specs) == 60
    assert {s.label for s in specs} == set(CODES)
    assert all(s.duration_s == 8.0 and s.onset_s == 0.0 and s.payload_kg == 0.0 for s in specs)
    assert all(len(s.window_joints) == 1 for s in specs)
    # (8000 - N1) / 29 + 1 windows per joint, 6 joints per condition
    assert paper_windows_per_condition(1024) == 6 * 241
    assert paper_windows_per_condition(256) == 6 * 268


def test_generalization_protocol_randomises_and_balances_labels():
    specs = generalization_episodes(seed=4, num_episodes=100)
    assert sorted(s.label for s in specs) == sorted(CODES * 10)
    assert len({s.payload_kg for s in specs}) == 100
    assert len({s.trajectory.frequency for s in specs}) == 100
    assert {s.split for s in specs} == {"train", "val", "test"}
    for code in CODES:
        assert {s.split for s in specs if s.label == code} == {"train", "val", "test"}


def test_generalization_episodes_are_deterministic_per_seed():
    assert generalization_episodes(7, 20) == generalization_episodes(7, 20)
    assert generalization_episodes(7, 20) != generalization_episodes(8, 20)


@pytest.fixture(scope="module")
def small_datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    generate("generalization", root / "gen", seed=3, num_episodes=30, progress=False)
    return root


def test_no_test_window_overlaps_a_training_window(small_datasets):
    ws = build_windows(Dataset(small_datasets / "gen"), 512, 32, Fusion())
    train_eps = set(ws.episode[ws.split == 0].tolist())
    test_eps = set(ws.episode[ws.split == 2].tolist())
    assert train_eps and test_eps and not train_eps & test_eps
    # windows of one episode never leave it: test samples are disjoint from training samples
    for split in (0, 2):
        assert set(ws.stream[ws.split == split].tolist()).isdisjoint(set(ws.stream[ws.split == 2 - split].tolist()))


def test_dataset_files_hold_every_stream_and_parameter(small_datasets):
    ds = Dataset(small_datasets / "gen")
    assert len(ds) == 30
    record, arrays = next(ds.episodes())
    for key in ("q_ref", "qd_ref", "q_sensor", "v_sensor", "tau_meas", "tau_cmd", "q_true", "label"):
        assert arrays[key].shape == (8000, 6)
    for key in ("trajectory", "payload_kg", "noise_scale", "fault", "onset_s", "fault_joint", "seed", "split"):
        assert key in record.spec


def test_generation_is_deterministic(tmp_path):
    generate("generalization", tmp_path / "a", seed=9, num_episodes=2, workers=1, progress=False)
    generate("generalization", tmp_path / "b", seed=9, num_episodes=2, workers=2, progress=False)
    a, b = Dataset(tmp_path / "a"), Dataset(tmp_path / "b")
    for (_, x), (_, y) in zip(a.episodes(), b.episodes()):
        np.testing.assert_array_equal(x["q_sensor"], y["q_sensor"])


def test_paper_windows_are_split_at_random_and_leak(tmp_path):
    from sim_joint import protocols

    # Two conditions suffice to check the split rule (the full protocol has 60 episodes).
    generate("paper", tmp_path / "paper", seed=0, progress=False, limit=2)
    ws = build_windows(Dataset(tmp_path / "paper"), 1024, PAPER_HOP, Fusion())
    assert len(ws) == 2 * 241
    fractions = np.bincount(ws.split, minlength=3) / len(ws)
    np.testing.assert_allclose(fractions, protocols.PAPER_SPLIT, atol=0.01)
    # the same stream (episode) feeds train and test: overlapping windows on both sides
    assert set(ws.stream[ws.split == 0].tolist()) & set(ws.stream[ws.split == 2].tolist())
