"""Data protocols.

The paper protocol's counts, the generalization protocol's episode split and its model-mismatch option,
and generate_dataset's command line.
"""

import json
from dataclasses import replace

import numpy as np
import pytest

from fault_monitor.dataset import Dataset
from fault_monitor.fusion import Fusion
from fault_monitor.labels import CODES
from fault_monitor.model_input import InputSpec
from fault_monitor.windows import build_windows
from sim_joint.generate_dataset import generate, main, simulate
from sim_joint.mismatch import ModelMismatch
from sim_joint.protocols import (PAPER_HOP, EpisodeSpec, episodes_for, generalization_episodes, paper_episodes,
                                 paper_windows_per_condition)

FUSED = InputSpec(kind="fused", context=False, fusion=Fusion())  # the split rules do not depend on the input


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
    generate("generalization", root / "gen", seed=3, num_episodes=30, progress=False, calibration=False)
    return root


def test_no_test_window_overlaps_a_training_window(small_datasets):
    ws = build_windows(Dataset(small_datasets / "gen"), 512, 32, FUSED)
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
    # Without the commissioning runs (6 x 8 s of simulation per episode): the episodes are compared.
    generate("generalization", tmp_path / "a", seed=9, num_episodes=2, workers=1, progress=False, calibration=False)
    generate("generalization", tmp_path / "b", seed=9, num_episodes=2, workers=2, progress=False, calibration=False)
    a, b = Dataset(tmp_path / "a"), Dataset(tmp_path / "b")
    for (_, x), (_, y) in zip(a.episodes(), b.episodes()):
        np.testing.assert_array_equal(x["q_sensor"], y["q_sensor"])


def test_paper_windows_are_split_at_random_and_leak(tmp_path):
    from sim_joint import protocols

    # Two conditions suffice to check the split rule (the full protocol has 60 episodes).
    generate("paper", tmp_path / "paper", seed=0, progress=False, limit=2)
    ws = build_windows(Dataset(tmp_path / "paper"), 1024, PAPER_HOP, FUSED)
    assert len(ws) == 2 * 241
    fractions = np.bincount(ws.split, minlength=3) / len(ws)
    np.testing.assert_allclose(fractions, protocols.PAPER_SPLIT, atol=0.01)
    # the same stream (episode) feeds train and test: overlapping windows on both sides
    assert set(ws.stream[ws.split == 0].tolist()) & set(ws.stream[ws.split == 2].tolist())


def test_mismatch_is_drawn_per_episode_and_changes_nothing_else():
    plain = generalization_episodes(seed=4, num_episodes=30)
    drawn = generalization_episodes(seed=4, num_episodes=30, mismatch_max=0.1)
    fixed = generalization_episodes(seed=4, num_episodes=30, mismatch_fixed=0.2)
    assert all(s.mismatch == 0.0 for s in plain)
    magnitudes = [s.mismatch for s in drawn]
    assert all(0.0 <= m <= 0.1 for m in magnitudes) and len(set(magnitudes)) == 30
    assert drawn == generalization_episodes(seed=4, num_episodes=30, mismatch_max=0.1)
    assert all(s.mismatch == 0.2 for s in fixed)
    for a, b, c in zip(plain, drawn, fixed):
        assert replace(b, mismatch=0.0) == a and replace(c, mismatch=0.0) == a
    spec = drawn[0]
    assert spec.sim_config().mismatch == ModelMismatch(spec.mismatch, spec.seed)
    assert spec.sim_config().payload_kg == spec.payload_kg  # the controller is told the estimate
    assert EpisodeSpec.from_dict(spec.to_dict()) == spec


def test_episode_specs_written_before_mismatch_existed_still_load():
    d = generalization_episodes(seed=4, num_episodes=1)[0].to_dict()
    del d["mismatch"]
    assert EpisodeSpec.from_dict(d).mismatch == 0.0


def test_bad_mismatch_options_are_refused():
    with pytest.raises(ValueError, match="not both"):
        generalization_episodes(seed=1, num_episodes=5, mismatch_max=0.1, mismatch_fixed=0.1)
    with pytest.raises(ValueError, match="mismatch_max must lie in"):
        generalization_episodes(seed=1, num_episodes=5, mismatch_max=0.9)
    with pytest.raises(ValueError, match="generalization protocol"):
        episodes_for("paper", 1, mismatch_fixed=0.1)


def test_generate_dataset_with_mismatch_stores_magnitude_and_payload_estimate(tmp_path, capsys):
    out = tmp_path / "mm"
    assert main(["--episodes", "10", "--limit", "2", "--seed", "2", "--mismatch", "0.1", "--workers", "1",
                 "--out", str(out)]) == 0
    ds = Dataset(out)
    assert ds.header["mismatch"] == {"mode": "uniform", "max": 0.1}
    lines = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    expected = generalization_episodes(seed=2, num_episodes=10, mismatch_max=0.1)[:2]
    assert [line["spec"]["mismatch"] for line in lines] == [s.mismatch for s in expected]
    assert [line["spec"]["payload_kg"] for line in lines] == [s.payload_kg for s in expected]
    record, arrays = next(ds.episodes())
    nominal = simulate(replace(EpisodeSpec.from_dict(record.spec), mismatch=0.0))
    assert not np.allclose(arrays["tau_meas"], nominal["tau_meas"].astype(np.float32))  # the plant differed


@pytest.mark.parametrize("args, message", [
    (["--mismatch", "0.6"], "--mismatch must lie in [0, 0.5]"),
    (["--mismatch-fixed", "nan"], "--mismatch-fixed must lie in"),
    (["--mismatch", "0.1", "--mismatch-fixed", "0.1"], "not allowed with argument"),
    (["--protocol", "paper", "--mismatch", "0.1"], "generalization protocol only"),
])
def test_generate_dataset_refuses_bad_mismatch_arguments(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--out", str(tmp_path / "never")])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize("args, expected", [(["--limit", "0"], "--limit must be >= 1"),
                                            (["--limit", "-3"], "--limit must be >= 1"),
                                            (["--workers", "0"], "--workers must be >= 1"),
                                            (["--workers", "-2"], "--workers must be >= 1")])
def test_generate_dataset_refuses_counts_below_one(tmp_path, capsys, args, expected):
    """--limit 0 wrote an empty dataset and --limit -3 dropped the last three episodes, both with exit 0."""
    with pytest.raises(SystemExit) as exit_info:
        main(["--episodes", "5", "--out", str(tmp_path / "d"), *args])
    assert exit_info.value.code == 2 and expected in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_generate_dataset_refuses_an_out_below_a_file(tmp_path, capsys):
    """It was a NotADirectoryError traceback."""
    (tmp_path / "a_file").write_text("")
    with pytest.raises(SystemExit) as exit_info:
        main(["--episodes", "2", "--out", str(tmp_path / "a_file" / "d")])
    assert exit_info.value.code == 2 and "a_file is a file, not a directory" in capsys.readouterr().err
