"""Saving and loading models; every refusal names the file and the problem, before any allocation."""

import json
import subprocess

import numpy as np
import pytest
import torch

from conftest import REPO, executable, load_script
from model_fixtures import write_untrained_model

from fault_monitor.model_io import ModelLoadError, describe_operating_point, load_model, metadata_path, sha256_of


@pytest.fixture
def model_path(tmp_path):
    return write_untrained_model(tmp_path / "m.pt")


def edit_metadata(path, **changes):
    meta = json.loads(metadata_path(path).read_text())
    for key, value in changes.items():
        target, _, leaf = key.rpartition(".")
        node = meta
        for part in filter(None, target.split(".")):
            node = node[part]
        node[leaf] = value
    metadata_path(path).write_text(json.dumps(meta))


def test_round_trip_gives_the_same_outputs(model_path):
    a = load_model(model_path)
    b = load_model(model_path)
    x = np.random.default_rng(0).standard_normal((3, a.spec.channels, 256)).astype(np.float32)
    np.testing.assert_array_equal(a.predict_proba(x), b.predict_proba(x))
    assert a.window == 256 and a.spec.kind == "residual" and a.spec.context
    assert a.model_id.startswith("dcnn-")
    np.testing.assert_allclose(a.predict_proba(x).sum(1), 1.0, rtol=1e-5)


def test_missing_file(tmp_path):
    with pytest.raises(ModelLoadError, match=r"nothere\.pt: model file not found"):
        load_model(tmp_path / "nothere.pt")


def test_directory_instead_of_file(tmp_path):
    (tmp_path / "models").mkdir()
    with pytest.raises(ModelLoadError, match=r"models: is a directory, not a model file"):
        load_model(tmp_path / "models")


def test_missing_metadata(model_path):
    metadata_path(model_path).unlink()
    with pytest.raises(ModelLoadError, match="metadata file not found"):
        load_model(model_path)


def test_truncated_or_altered_weights_fail_the_hash_before_unpickling(model_path):
    data = model_path.read_bytes()
    model_path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelLoadError, match="SHA-256 differs"):
        load_model(model_path)


def test_truncated_file_with_a_matching_hash(model_path):
    data = model_path.read_bytes()
    model_path.write_bytes(data[: len(data) // 2])
    edit_metadata(model_path, sha256=sha256_of(model_path))
    with pytest.raises(ModelLoadError, match="truncated or corrupted"):
        load_model(model_path)


def test_pickled_code_is_refused(tmp_path, model_path):
    class Payload:
        def __reduce__(self):
            return (print, ("this would run on load",))

    evil = tmp_path / "evil.pt"
    torch.save({"weights": torch.zeros(2), "surprise": Payload()}, evil)
    metadata_path(evil).write_text(metadata_path(model_path).read_text())
    with pytest.raises(ModelLoadError, match="SHA-256 differs"):   # never unpickled
        load_model(evil)
    edit_metadata(evil, sha256=sha256_of(evil))
    with pytest.raises(ModelLoadError, match="pickled code"):
        load_model(evil)


@pytest.mark.parametrize("changes, message", [
    ({"window": 1000}, "not a multiple of 256"),
    ({"window": "abc"}, "window = 'abc', expected an integer"),
    ({"window": 256 * 2 ** 22}, "expected an integer in \\[256, 16384\\]"),
    ({"window": True}, "expected an integer"),
    ({"channels": "x"}, "channels = 'x', expected an integer"),
    ({"channels": 3}, "3 input channels, but the input 'residual'"),
    ({"joint_names": 5}, "joint_names must be a list"),
    ({"joint_names": ["a", "a", "b", "c", "d", "e"]}, "joint_names must be a list of distinct"),
    ({"joint_names": ["a", "b"]}, "the input covers 6 joints, joint_names lists 2"),
    ({"operating_point": {"class_prior": [0.1] * 9, "alpha": 0.5}}, "class_prior needs 10 finite values"),
    ({"operating_point": {"class_prior": [0.0] * 10, "alpha": 0.5}}, "class_prior needs 10 finite values > 0"),
    ({"operating_point": {"class_prior": [0.1] * 10, "alpha": "x"}}, "invalid operating_point"),
    ({"operating_point": {"class_prior": [0.1] * 10, "alpha": float("inf")}}, "alpha"),
    ({"input.kind": "magic"}, "invalid input description"),
    ({"input.residual.noise": [0.1, 0.1]}, "invalid input description|residual noise has 2 values"),
    ({"architecture": "Transformer"}, "unknown architecture"),
    ({"sha256": "abc"}, "sha256 must be 64 hex digits"),
    ({"observability.offset_rule_out": 1}, "offset_rule_out must be true or false, got 1"),
    # the rule reads the estimate as the offset: wrong for a fit through the onset (this fixture's)
    ({"observability.offset_rule_out": True}, "offset_rule_out needs a sensor fit that restarts at an onset"),
    ({"observability.offset_rule_out_settle_s": "3"}, "offset_rule_out_settle_s must be a finite number of seconds"),
    ({"observability.offset_rule_out_settle_s": -1}, "offset_rule_out_settle_s must be a finite number of seconds"),
])
def test_bad_metadata_is_refused_with_the_reason(model_path, changes, message):
    edit_metadata(model_path, **changes)
    with pytest.raises(ModelLoadError, match=message):
        load_model(model_path)


def test_label_set_and_window_expectations(model_path):
    with pytest.raises(ModelLoadError, match="window N1 = 256, expected 1024"):
        load_model(model_path, expect_window=1024)
    meta = json.loads(metadata_path(model_path).read_text())
    edit_metadata(model_path, labels=meta["labels"][:-1])
    with pytest.raises(ModelLoadError, match="another label set"):
        load_model(model_path)


def test_weights_that_do_not_fit_the_declared_shape(model_path):
    edit_metadata(model_path, window=512)
    with pytest.raises(ModelLoadError, match="do not fit"):
        load_model(model_path)


def test_corrupt_metadata(model_path):
    metadata_path(model_path).write_text("{not json")
    with pytest.raises(ModelLoadError, match="corrupt metadata"):
        load_model(model_path)


def test_a_model_from_before_the_residual_front_end_still_loads(tmp_path):
    old = load_model(write_untrained_model(tmp_path / "old.pt", kind="two_channel", context=True))
    assert old.spec.kind == "two_channel" and old.spec.channels == 18


@pytest.mark.parametrize("changes", [{"window": "abc"}, {"operating_point": {"class_prior": [0.0] * 10, "alpha": 1}}])
def test_evaluate_refuses_a_bad_model_without_a_traceback(tmp_path, model_path, changes):
    edit_metadata(model_path, **changes)
    result = subprocess.run([executable("evaluate"), "--model", str(model_path), "--data", str(tmp_path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "evaluate:" in result.stderr and "Traceback" not in result.stderr


def test_evaluate_refuses_an_out_below_a_file_before_evaluating(tmp_path, capsys):
    """--out below a file was a FileExistsError traceback after the whole evaluation."""
    from fault_monitor.evaluate import main
    (tmp_path / "a_file").write_text("")
    assert main(["--data", str(tmp_path / "not_read"), "--out", str(tmp_path / "a_file" / "eval")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "a_file is a file, not a directory" in err and "not_read" not in err, err


PRIOR = [0.02] * 9 + [0.82]


def test_set_alpha_moves_the_operating_point(model_path):
    edit_metadata(model_path, operating_point={"class_prior": PRIOR, "alpha": 0.75})
    model = load_model(model_path)
    x = np.random.default_rng(1).standard_normal((4, model.spec.channels, 256)).astype(np.float32)
    at_model = model.predict_proba(x)
    model.set_alpha(0.0)
    np.testing.assert_allclose(model.predict_proba(x), model.predict_proba(x, operating_point=False))
    model.set_alpha(0.75)
    np.testing.assert_allclose(model.predict_proba(x), at_model)
    model.set_alpha(2.0)   # a larger power favours the frequent class
    assert (model.predict_proba(x)[:, -1] > at_model[:, -1]).all()
    assert model.meta["operating_point"]["alpha"] == 2.0


@pytest.mark.parametrize("alpha", [-0.1, 4.5, float("nan")])
def test_set_alpha_refuses_a_power_outside_the_range(model_path, alpha):
    edit_metadata(model_path, operating_point={"class_prior": PRIOR, "alpha": 0.75})
    model = load_model(model_path)
    with pytest.raises(ModelLoadError, match=r"operating_point.alpha = .* outside \[0, 4\]"):
        model.set_alpha(alpha)


def test_set_alpha_needs_a_class_prior(model_path):
    with pytest.raises(ModelLoadError, match="no operating_point"):
        load_model(model_path).set_alpha(0.5)


@pytest.mark.parametrize("args, expected", [
    (["--alpha", "nan"], "--alpha must lie in [0, 4], got nan"),
    (["--alpha", "-1"], "--alpha must lie in [0, 4], got -1.0"),
    (["--alpha", "0.5", "--raw"], "--raw is --alpha 0: give one of them"),
])
def test_evaluate_refuses_a_bad_alpha_before_reading_anything(tmp_path, capsys, args, expected):
    from fault_monitor.evaluate import main
    with pytest.raises(SystemExit) as exit_info:
        main(["--data", str(tmp_path / "not_read"), *args])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and expected in err and "not_read" not in err, err


def test_a_class_wise_operating_point_weighs_each_class_by_its_own_power(model_path):
    powers = [0.25, 0.25, 0.25, 0.75, 0.25, 0.75, 0.75, 0.25, 0.25, 0.75]
    edit_metadata(model_path, operating_point={"class_prior": PRIOR, "alpha": 0.75, "class_alpha": powers})
    model = load_model(model_path)
    prior = np.asarray(PRIOR) / sum(PRIOR)
    np.testing.assert_allclose(model.log_prior, np.asarray(powers) * np.log(prior))
    assert describe_operating_point(model.meta["operating_point"]) == "0.75 (F1 F2 F3 F5 F8 F9 0.25)"
    model.set_alpha(0.5)   # a power for every class replaces the class-wise one
    assert "class_alpha" not in model.meta["operating_point"]
    np.testing.assert_allclose(model.log_prior, 0.5 * np.log(prior))
    assert describe_operating_point(model.meta["operating_point"]) == "0.5"


@pytest.mark.parametrize("powers, why", [([0.25] * 9, r"class_alpha needs 10 values in \[0, 4\]"),
                                         ([0.25] * 9 + [-1.0], r"class_alpha needs 10 values"),
                                         ([0.25] * 9 + [float("nan")], r"class_alpha needs 10 values"),
                                         ("0.25", "class_alpha")])
def test_a_bad_class_wise_operating_point_is_refused_by_name(model_path, powers, why):
    edit_metadata(model_path, operating_point={"class_prior": PRIOR, "alpha": 0.75, "class_alpha": powers})
    with pytest.raises(ModelLoadError, match=why):
        load_model(model_path)


def test_set_operating_point_writes_class_wise_powers_and_keeps_the_weights(model_path, capsys):
    tool = load_script(REPO / "tools" / "set_operating_point.py")
    edit_metadata(model_path, operating_point={"class_prior": PRIOR, "alpha": 0.75})
    digest = sha256_of(model_path)
    assert tool.main(["--model", str(model_path), "--class-alpha", "F2=0.25", "F8=0"]) == 0
    model = load_model(model_path)
    assert sha256_of(model_path) == digest and model.meta["sha256"] == digest
    assert model.meta["operating_point"]["class_alpha"] == [0.75, 0.25] + [0.75] * 5 + [0.0, 0.75, 0.75]
    assert "0.75 (F2 0.25) (F8 0)" in capsys.readouterr().out
    assert tool.main(["--model", str(model_path), "--clear"]) == 0
    assert "class_alpha" not in load_model(model_path).meta["operating_point"]


@pytest.mark.parametrize("args, expected", [(["--class-alpha", "F11=0.2"], "expected CODE=POWER"),
                                            (["--class-alpha", "F2"], "expected CODE=POWER"),
                                            (["--class-alpha", "F2=9"], "class_alpha needs 10 values in [0, 4]")])
def test_set_operating_point_refuses_bad_powers_and_writes_nothing(model_path, capsys, args, expected):
    tool = load_script(REPO / "tools" / "set_operating_point.py")
    edit_metadata(model_path, operating_point={"class_prior": PRIOR, "alpha": 0.75})
    before = metadata_path(model_path).read_text()
    try:
        code = tool.main(["--model", str(model_path), *args])
    except SystemExit as exc:
        code = exc.code
    assert code not in (0, None)
    captured = capsys.readouterr()
    assert expected in (captured.err + str(code)), (captured, code)
    assert metadata_path(model_path).read_text() == before


def test_set_rule_out_settle_writes_the_wait_and_keeps_the_weights(model_path, capsys):
    tool = load_script(REPO / "tools" / "set_rule_out_settle.py")
    with pytest.raises(SystemExit) as refused:                                   # no rule-out on this fixture
        tool.main(["--model", str(model_path), "--seconds", "3"])
    assert refused.value.code == 2 and "has no offset rule-out" in capsys.readouterr().err
    edit_metadata(model_path, **{"input.residual.estimator.restart_jump": 0.0017,
                                 "observability.offset_rule_out": True})
    digest = sha256_of(model_path)
    assert tool.main(["--model", str(model_path), "--seconds", "3"]) == 0
    model = load_model(model_path)
    assert model.observability.offset_rule_out_settle_s == 3.0 and sha256_of(model_path) == digest
    assert "waits 3 s" in capsys.readouterr().out
    before = metadata_path(model_path).read_text()
    for bad in ("-1", "nan"):
        with pytest.raises(SystemExit):
            tool.main(["--model", str(model_path), "--seconds", bad])
        assert "--seconds must be a finite number of seconds >= 0" in capsys.readouterr().err
    assert metadata_path(model_path).read_text() == before
