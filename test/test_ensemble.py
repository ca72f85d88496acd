"""Ensembles: tools/ensemble_models.py joins trained models into one file that every consumer loads."""

import json

import numpy as np
import pytest
import torch

from conftest import REPO, load_script
from model_fixtures import write_untrained_model

from fault_monitor.classifiers.ensemble import Ensemble
from fault_monitor.inference import InferenceBackend
from fault_monitor.model_io import ModelLoadError, load_model, metadata_path
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import feed_arrays
from fault_monitor.robot_model import build_robot_model
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

PRIOR = [0.02] * 9 + [0.82]


@pytest.fixture
def tool():
    return load_script(REPO / "tools" / "ensemble_models.py")


def member(path, seed, **changes):
    write_untrained_model(path, seed=seed)
    meta = json.loads(metadata_path(path).read_text())
    meta |= {"operating_point": {"class_prior": PRIOR, "alpha": 0.75, "class_alpha": [0.25] + [0.75] * 9},
             "training": {"seed": seed, "best_epoch": 3}, "command": f"train --seed {seed}"} | changes
    metadata_path(path).write_text(json.dumps(meta))
    return path


def test_an_ensemble_is_the_mean_of_its_members_log_probabilities(tmp_path, tool, capsys):
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1, 2)]
    out = tmp_path / "ensemble.pt"
    assert tool.main(["--members", *map(str, paths), "--out", str(out)]) == 0
    assert "3 members" in capsys.readouterr().out
    ensemble, members = load_model(out), [load_model(p) for p in paths]
    assert isinstance(ensemble.module, Ensemble) and len(ensemble.module.members) == 3
    assert [m["model_id"] for m in ensemble.meta["members"]] == [m.model_id for m in members]
    assert [m["seed"] for m in ensemble.meta["members"]] == [0, 1, 2]
    assert ensemble.meta["metrics"] == {}, "the first member's test metrics are not the ensemble's"
    assert ensemble.meta["operating_point"] == members[0].meta["operating_point"]
    np.testing.assert_array_equal(ensemble.log_prior, members[0].log_prior)
    x = np.random.default_rng(0).normal(size=(5, ensemble.spec.channels, ensemble.window)).astype(np.float32)
    expected = np.mean([torch.from_numpy(m.logits(x)).log_softmax(-1).numpy() for m in members], axis=0)
    np.testing.assert_allclose(ensemble.logits(x), expected, rtol=1e-5, atol=1e-5)


def test_an_ensemble_runs_through_onnxruntime_as_through_torch(tmp_path, tool):
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1)]
    out = tmp_path / "ensemble.pt"
    assert tool.main(["--members", *map(str, paths), "--out", str(out)]) == 0
    model = load_model(out)
    x = np.random.default_rng(1).normal(size=(6, model.spec.channels, model.window)).astype(np.float32)
    reference = model.logits(x)
    backend = InferenceBackend.for_module(model.module, model.model_id, (model.spec.channels, model.window),
                                          prefer="onnx", cache_dir=tmp_path)
    assert backend.name == "onnxruntime"
    np.testing.assert_allclose(backend.logits(x), reference, rtol=1e-4, atol=1e-4)


def test_the_monitor_pipeline_labels_with_an_ensemble_file(tmp_path, tool):
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1)]
    out = tmp_path / "ensemble.pt"
    assert tool.main(["--members", *map(str, paths), "--out", str(out)]) == 0
    streams = ArmSimulator(SimConfig(seed=4)).run(900)
    pipeline = MonitorPipeline(load_model(out), PipelineConfig(joints=JOINT_NAMES, hop=50),
                               build_robot_model(None, JOINT_NAMES), clock_ns=lambda: 0)
    result = feed_arrays(pipeline, 1_000 * 10**9 + np.arange(900) * 10**6, JOINT_NAMES, streams)
    result.extend(pipeline.flush())
    done = [vs for _, vs in result.hops if all(v.raw_label is not None for v in vs)]
    assert done, "no window classified"
    assert all(abs(sum(v.probabilities) - 1.0) < 1e-3 for vs in done for v in vs)


@pytest.mark.parametrize("changes, why", [
    ({"window": 512}, "its window differs"),
    ({"joint_names": ["a", "b", "c", "d", "e", "f"]}, "its joint_names differs"),
    ({"operating_point": {"class_prior": [0.1] * 10, "alpha": 0.75}}, "its class prior differs"),
])
def test_members_that_read_their_input_differently_are_refused_by_name(tmp_path, tool, capsys, changes, why):
    first = member(tmp_path / "a.pt", 0)
    second = tmp_path / "b.pt"
    if "window" in changes:
        write_untrained_model(second, window=512, seed=1)
        meta = json.loads(metadata_path(second).read_text())
        meta["operating_point"] = {"class_prior": PRIOR, "alpha": 0.75}
        metadata_path(second).write_text(json.dumps(meta))
    else:
        member(second, 1, **changes)
    out = tmp_path / "e.pt"
    assert tool.main(["--members", str(first), str(second), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{second}: {why}" in err and "Traceback" not in err, err
    assert not out.exists()


def test_bad_member_lists_are_refused(tmp_path, tool, capsys):
    one = member(tmp_path / "a.pt", 0)
    for args, expected in ((["--members", str(one)], "--members needs 2 to 16 model files, got 1"),
                           (["--members", str(one), str(one)], "--members names a file twice"),
                           (["--members", str(one), str(tmp_path / "none.pt")], "none.pt: model file not found")):
        if "none.pt" in expected:
            assert tool.main([*args, "--out", str(tmp_path / "e.pt")]) == 2
        else:
            with pytest.raises(SystemExit) as exit_info:
                tool.main([*args, "--out", str(tmp_path / "e.pt")])
            assert exit_info.value.code == 2
        assert expected in capsys.readouterr().err


def test_an_ensemble_of_ensembles_is_refused(tmp_path, tool, capsys):
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1)]
    assert tool.main(["--members", *map(str, paths), "--out", str(tmp_path / "e.pt")]) == 0
    capsys.readouterr()
    assert tool.main(["--members", str(tmp_path / "e.pt"), str(paths[0]), "--out", str(tmp_path / "f.pt")]) == 2
    assert "is an ensemble already; give its members instead" in capsys.readouterr().err


@pytest.mark.parametrize("members, why", [([{"model_id": "x"}], "members must list 2 to 16 networks"),
                                          ("two", "members must list 2 to 16 networks"),
                                          ([{"model_id": "x"}, {"seed": 1}], "each with its model_id")])
def test_bad_members_metadata_is_refused_by_name(tmp_path, tool, members, why):
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1)]
    out = tmp_path / "e.pt"
    assert tool.main(["--members", *map(str, paths), "--out", str(out)]) == 0
    meta = json.loads(metadata_path(out).read_text())
    meta["members"] = members
    metadata_path(out).write_text(json.dumps(meta))
    with pytest.raises(ModelLoadError, match=why):
        load_model(out)


def test_weights_of_another_member_count_are_refused_by_name(tmp_path, tool):
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1)]
    out = tmp_path / "e.pt"
    assert tool.main(["--members", *map(str, paths), "--out", str(out)]) == 0
    meta = json.loads(metadata_path(out).read_text())
    meta["members"].append({"model_id": "dcnn-000000000000"})
    metadata_path(out).write_text(json.dumps(meta))
    with pytest.raises(ModelLoadError, match="weights do not fit an ensemble of 3 DCNNs"):
        load_model(out)


def test_a_key_an_older_member_lacks_counts_as_its_default(tmp_path, tool):
    older, newer = member(tmp_path / "a.pt", 0), member(tmp_path / "b.pt", 1)
    meta = json.loads(metadata_path(older).read_text())
    if meta["input"].get("residual", {}).get("estimator", {}).pop("misfit_scaling", None) is None:
        pytest.skip("the test model's input has no estimator misfit_scaling to drop")
    metadata_path(older).write_text(json.dumps(meta))
    assert tool.main(["--members", str(older), str(newer), "--out", str(tmp_path / "e.pt")]) == 0


def test_bench_ensemble_scores_the_ensemble_as_evaluate_scores_its_file(tmp_path, tool, monkeypatch):
    from fault_monitor.evaluate import evaluate
    from sim_joint.generate_dataset import generate

    monkeypatch.syspath_prepend(str(REPO / "bench"))   # the bench scripts import their common.py
    bench = load_script(REPO / "bench" / "bench_ensemble.py")
    data = tmp_path / "d"
    generate("generalization", data, seed=5, num_episodes=2, workers=1, progress=False, calibration=False)
    paths = [member(tmp_path / f"m{seed}.pt", seed) for seed in (0, 1)]
    members = [load_model(p) for p in paths]
    rows = bench.dataset_rows(members, data, 64, raw=False)
    assert [r["model"] for r in rows] == [m.model_id for m in members] + ["ensemble of 2"]
    out = tmp_path / "e.pt"
    assert tool.main(["--members", *map(str, paths), "--out", str(out)]) == 0
    summary, _, _ = evaluate(load_model(out), data, split="all", hop=64)
    seen = summary["observability"]
    assert rows[-1]["observable balanced %"] == round(100 * seen["observable_balanced_accuracy"], 2)
    assert rows[-1]["set accuracy %"] == round(100 * seen["set_accuracy"], 2)
    assert rows[-1]["balanced %"] == round(100 * summary["balanced_accuracy"], 2)


@pytest.mark.parametrize("args, expected", [
    (["--members", "{a}", "--data", "{tmp}"], "--members needs 2 or more model files"),
    (["--members", "{a}", "{a}", "--data", "{tmp}/none"], "none: no dataset.json"),
    (["--members", "{a}", "{tmp}/none.pt", "--data", "{tmp}"], "none.pt: model file not found"),
])
def test_bench_ensemble_refuses_bad_input_by_name(tmp_path, capsys, monkeypatch, args, expected):
    monkeypatch.syspath_prepend(str(REPO / "bench"))
    bench = load_script(REPO / "bench" / "bench_ensemble.py")
    a = member(tmp_path / "a.pt", 0)
    (tmp_path / "dataset.json").write_text("{}")
    argv = [x.format(a=a, tmp=tmp_path) for x in args]
    try:
        code = bench.main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    err = capsys.readouterr().err
    assert code == 2 and expected in err and "Traceback" not in err, err
