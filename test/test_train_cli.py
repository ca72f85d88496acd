"""train's command line: a training setting that cannot work is refused before any data is read."""

import pytest

from fault_monitor.train import main
from fault_monitor.training import TrainConfig


@pytest.mark.parametrize("args, expected", [
    (["--epochs", "0"], "--epochs must be >= 1"),                 # wrote an untrained model, exit 0
    (["--threads", "0"], "--threads must be >= 1"),               # torch RuntimeError traceback
    (["--max-per-class", "0"], "--max-per-class must be >= 1"),   # ZeroDivisionError traceback
    (["--batch-size", "0"], "--batch-size must be >= 1"),         # "range() arg 3 must not be zero"
    (["--patience", "0"], "--patience must be >= 1"),
    (["--lr", "nan"], "--lr must be a finite number > 0"),
    (["--lr", "-0.1"], "--lr must be a finite number > 0"),
    (["--lr-decay", "0"], "--lr-decay must lie in (0, 1]"),
    (["--lr-decay", "1.5"], "--lr-decay must lie in (0, 1]"),
    (["--weight-decay", "-1"], "--weight-decay must be a finite number >= 0"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--ema-decay", "1"], "--ema-decay must lie in [0, 1)"),     # an average that never moves off the start
    (["--ema-decay", "nan"], "--ema-decay must lie in [0, 1)"),
])
def test_unworkable_settings_are_refused_with_the_flag_named(tmp_path, capsys, args, expected):
    with pytest.raises(SystemExit) as exit_info:
        main(["--data", str(tmp_path / "not_read"), "--out", str(tmp_path / "m.pt"), *args])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and expected in err, err
    assert "Traceback" not in err and not (tmp_path / "m.pt").exists()


def test_the_library_refuses_them_too():
    with pytest.raises(ValueError, match="epochs must be >= 1"):
        TrainConfig(epochs=0)
    with pytest.raises(ValueError, match="lr_decay must lie in"):
        TrainConfig(lr_decay=float("inf"))
    assert TrainConfig().epochs >= 1   # the defaults are valid


def test_the_recipe_records_the_weight_average_only_when_it_is_used():
    """Every earlier model's metadata and every cached comparison run was keyed by the dict without it."""
    assert "ema_decay" not in TrainConfig().to_dict()
    assert TrainConfig(ema_decay=0.995).to_dict()["ema_decay"] == 0.995


def test_an_output_below_a_file_is_refused_before_training(tmp_path, capsys):
    """save_model's mkdir would have raised only after the training (a traceback, the run lost)."""
    (tmp_path / "a_file").write_text("")
    assert main(["--data", str(tmp_path / "not_read"), "--out", str(tmp_path / "a_file" / "m.pt")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "a_file is a file, not a directory" in err and "not_read" not in err, err


def test_an_out_that_is_a_directory_is_refused_before_training(tmp_path, capsys):
    """torch.save into a directory raised a RuntimeError traceback after the whole training."""
    (tmp_path / "models").mkdir()
    assert main(["--data", str(tmp_path / "not_read"), "--out", str(tmp_path / "models")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is a directory" in err and "not_read" not in err, err


def test_an_out_path_that_cannot_be_checked_is_refused(tmp_path, capsys):
    """Path.exists() raises OSError for a name too long (and for a directory it may not read): a traceback."""
    assert main(["--data", str(tmp_path / "not_read"), "--out", str(tmp_path / ("x" * 300) / "m.pt")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "cannot check" in err and "Traceback" not in err, err


@pytest.fixture(scope="module")
def one_episode_dataset(tmp_path_factory):
    """One generalization episode with its calibration identified as read (torque_lead 0)."""
    from sim_joint.generate_dataset import generate

    out = tmp_path_factory.mktemp("data") / "one"
    generate("generalization", out, seed=1, num_episodes=10, workers=1, progress=False, limit=1)
    return out


def test_residuals_paired_unlike_the_datasets_calibrations_are_refused(one_episode_dataset, tmp_path, capsys):
    """A calibration identified with one pairing of torque and state is a model error under the other."""
    from fault_monitor.dataset import Dataset

    assert Dataset(one_episode_dataset).torque_lead == 0
    code = main(["--data", str(one_episode_dataset), "--out", str(tmp_path / "m.pt"), "--torque-lead", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "its calibrations were identified with torque_lead 0" in err, err
    assert "Traceback" not in err and not (tmp_path / "m.pt").exists()


def test_a_dataset_header_with_an_unknown_pairing_is_refused(one_episode_dataset, tmp_path):
    import json
    import shutil

    from fault_monitor.dataset import Dataset, DatasetError

    copy = tmp_path / "copy"
    shutil.copytree(one_episode_dataset, copy)
    header = json.loads((copy / "dataset.json").read_text())
    header["calibration"]["torque_lead"] = "1"
    (copy / "dataset.json").write_text(json.dumps(header))
    with pytest.raises(DatasetError, match="calibration torque_lead must be 0 or 1, got '1'"):
        Dataset(copy).torque_lead


def test_the_offset_rule_out_comes_with_an_estimator_that_restarts_at_an_onset(one_episode_dataset):
    """A fit through an onset keeps the healthy past: its estimate is not the offset, nothing may be ruled out."""
    from fault_monitor.dataset import Dataset
    from fault_monitor.train import calibrate_observability, input_spec

    data = Dataset(one_episode_dataset)
    for restart, scaled, expected in ((0.1, False, True), (0.0, False, False), (0.1, True, False)):
        spec = input_spec(data, "residual", True, misfit_scaling=scaled, restart_jump_deg=restart)
        config = calibrate_observability(data, spec, 512)
        assert config.offset_rule_out is expected
        # and it waits 6 of the estimator's time constants after the fit forgot its past (3 s)
        assert config.offset_rule_out_settle_s == (3.0 if expected else 0.0)
