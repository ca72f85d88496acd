"""The comparison library (fault_monitor.comparison) on a tiny simulated dataset.

A stage trains, caches and reports; a second call trains nothing; the figures, the ceiling and both
noise routes do what they say.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, load_script

from fault_monitor.comparison.noise import add_input_noise, stream_noise_windows
from fault_monitor.comparison.runs import find_run, run_name
from fault_monitor.comparison.scores import figures
from fault_monitor.comparison.settings import Settings, load_average
from fault_monitor.comparison.stages import combined_report, stage_methods, stage_seeds
from fault_monitor.comparison.store import WindowStore
from fault_monitor.dataset import append_index, write_episode, write_header
from fault_monitor.labels import CODES
from fault_monitor.metrics import ceiling
from fault_monitor.observability import HIDDEN_MODES
from sim_joint.generate_dataset import simulate
from sim_joint.protocols import paper_episodes
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import STREAMS


@pytest.fixture(scope="module")
def settings(tmp_path_factory) -> Settings:
    """Simulate the paper protocol's 10 conditions on shoulder_joint and foreArm_joint, 2 s each."""
    root = Path(tmp_path_factory.mktemp("comparison"))
    data = root / "paper"
    write_header(data, "paper", 5, JOINT_NAMES, STREAMS, {"num_episodes": 20})
    for spec in paper_episodes(seed=5):
        if spec.window_joints[0] in (0, 2):
            spec = replace(spec, duration_s=2.0)
            append_index(data, write_episode(data, spec.to_dict(), simulate(spec)))
    return Settings(paper_data=data, generalization_data=root / "none", results=root / "results",
                    cache=root / "cache", quick=True, methods=("SVM", "DCNN"), workers=1)


@pytest.fixture(scope="module")
def store(settings) -> WindowStore:
    return WindowStore(settings)


def test_a_stage_trains_caches_and_reports(settings, store):
    stage_methods(settings, store, "paper", time.perf_counter(), load_average())
    text = (settings.results / "compare_paper.md").read_text()
    for row in ("| SVM (e) |", "| DCNN (e) |", "| DCNN (c) |"):
        assert row in text
    assert "observable balanced %" in text and "Physical ceiling of this test split" in text
    run = find_run(settings, store, "paper", "SVM")
    assert run is not None and run.ok
    figs = run.figures
    assert 0.0 <= figs["balanced_accuracy"] <= 1.0 and figs["windows"] == run.result["windows"]["test"]
    assert set(figs["recall"]) == set(CODES) and figs["mean_set_size"] >= 1.0
    # shoulder_joint carries no gravity: its offsets have twins, so some fault windows are hidden
    assert figs["observable_windows"] < figs["windows"]
    # the previous input's windows are scored with the residual front end's hidden modes of their own samples
    old = find_run(settings, store, "paper", "DCNN", variant="c")
    assert old.predictions()["hidden"].any()
    # a second call trains nothing: the cached result is returned as it was
    written = (run.directory / "result.json").stat().st_mtime_ns
    stage_methods(settings, store, "paper", time.perf_counter(), load_average())
    assert (run.directory / "result.json").stat().st_mtime_ns == written
    combined_report(settings, store, time.perf_counter(), load_average())
    combined = (settings.results / "compare_methods.md").read_text()
    assert "| SVM (e) |" in combined and "generalization: no dataset" in combined
    rows = (settings.results / "compare_paper.csv").read_text().splitlines()
    assert rows[0].startswith("protocol,method,input") and len(rows) == 4


def test_a_changed_recipe_is_not_served_from_the_cache(settings, store):
    assert find_run(settings, store, "paper", "DCNN") is not None
    assert find_run(settings, store, "paper", "DCNN", epochs=3) is None


def test_figures_and_the_ceiling_of_twins():
    truth = np.array([1, 1, 9, 9, 0, 0])          # F2 F2 F10 F10 F1 F1
    hidden = np.zeros((6, len(HIDDEN_MODES)), dtype=bool)
    hidden[0, [HIDDEN_MODES.index("sensor_offset"), HIDDEN_MODES.index("sensor_offset_after_onset")]] = True
    # the first F2 is hidden: a twin of F10
    predicted = np.array([9, 1, 9, 9, 0, 2])
    f = figures(truth, predicted, hidden)
    assert f["accuracy"] == pytest.approx(4 / 6)
    assert f["observable_windows"] == 5 and f["observable_recall"]["F2"] == 1.0
    assert f["set_accuracy"] == pytest.approx(3 / 4)   # the hidden F2 said F10: its set holds F2
    label = np.array([9, 1, 9, 9, 0, 0])               # canonical: the hidden F2 is trained as F10
    c = ceiling(truth, label, np.zeros(6, dtype=np.int64))
    assert c["accuracy"] == pytest.approx(5 / 6) and c["hidden_windows"] == 1
    assert c["hidden_classes_by_joint"] == [(0, "F2")]


def test_input_noise_spares_the_indicator_channels_and_has_the_asked_power():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((64, 4, 4096)).astype(np.float32) + 3.0
    x[:, 3] = 1.0
    noisy = add_input_noise(x, 10.0, [3], np.random.default_rng(1))
    assert np.array_equal(noisy[:, 3], x[:, 3])
    ratio = np.mean(x[:, :3].astype(np.float64) ** 2) / np.mean((noisy[:, :3] - x[:, :3]) ** 2)
    assert 10 * np.log10(ratio) == pytest.approx(10.0, abs=0.1)


def test_stream_noise_recomputes_the_front_end_from_the_raw_streams(settings, store):
    """At an SNR of 200 dB the recomputed windows equal the stored ones; at 10 dB they do not."""
    test = store.get("paper", 512, "e").of_split("test")
    sample = test.subset(np.arange(0, len(test), max(1, len(test) // 40)))
    clean = sample.batch()
    assert np.allclose(stream_noise_windows(store, "paper", sample, 200.0).batch(), clean, rtol=1e-3, atol=1e-4)
    noisy = stream_noise_windows(store, "paper", sample, 10.0).batch()
    assert not np.allclose(noisy, clean, rtol=1e-2, atol=1e-3)
    # the indicator channels (frozen flags aside, which noise on the velocity clears) are untouched
    onehot = sample.spec.indicator_channels[-7:]
    assert np.array_equal(noisy[:, onehot], clean[:, onehot])


def test_the_seeds_stage_trains_as_many_seeds_as_asked(settings, store):
    stage_seeds(replace(settings, seeds=2), store, time.perf_counter(), load_average())
    text = (settings.results / "seeds_dcnn.md").read_text()
    assert "DCNN from 2 random initialisations" in text and "training seeds [0, 1]" in text
    rows = (settings.results / "seeds_dcnn.csv").read_text().splitlines()
    assert len(rows) == 3 and all(find_run(settings, store, "paper", "DCNN", seed=s) for s in (0, 1))


def test_the_cli_refuses_fewer_than_one_seed(capsys):
    cli = load_script(REPO / "bench" / "compare_methods.py")
    with pytest.raises(SystemExit):
        cli.parse(["--stage", "seeds", "--seeds", "0"])
    assert "--seeds must be at least 1, got 0" in capsys.readouterr().err
    for flag in ("--baseline-epochs", "--baseline-max-per-class", "--workers"):   # were tracebacks mid-run
        with pytest.raises(SystemExit):
            cli.parse(["--stage", "paper", flag, "0"])
        assert f"{flag} must be at least 1, got 0" in capsys.readouterr().err


def test_a_stage_asked_for_no_protocol_keeps_the_cached_ones_in_its_report(settings, store):
    """A rerun on one protocol once replaced the other protocol's tables: cached runs stay reported."""
    stage_seeds(replace(settings, seeds=2), store, time.perf_counter(), load_average())
    written = find_run(settings, store, "paper", "DCNN", seed=1).directory.joinpath("result.json").stat().st_mtime_ns
    (settings.results / "seeds_dcnn.md").unlink()
    stage_seeds(replace(settings, seeds=2, seed_protocols=()), store, time.perf_counter(), load_average())
    text = (settings.results / "seeds_dcnn.md").read_text()
    assert "| paper | 0 |" in text and "| paper | 1 |" in text
    assert find_run(settings, store, "paper", "DCNN", seed=1).directory.joinpath(
        "result.json").stat().st_mtime_ns == written  # nothing retrained


def test_the_sweep_files_each_input_apart_and_keys_its_replays_by_the_packages_code(tmp_path, monkeypatch):
    """A cached replay made before a tracker change was once reused after it: the key now covers the code."""
    import shutil

    import fault_monitor as package
    from fault_monitor.comparison.sweep import package_code, sweep_name

    assert sweep_name("e") == "window_sweep" and sweep_name("d") == "window_sweep_d"
    before = package_code()
    copy = tmp_path / "fault_monitor"
    shutil.copytree(Path(package.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(package, "__file__", str(copy / "__init__.py"))
    assert package_code() == before                        # the same sources: the same key
    tracker = copy / "pipeline" / "tracker.py"
    tracker.write_text(tracker.read_text() + "\n# changed\n")
    assert package_code() != before


def test_offset_evidence_reads_the_cached_run_and_counts_every_observable_offset_window(settings, store):
    stage_methods(settings, store, "paper", time.perf_counter(), load_average())   # cached: trains nothing
    bench = load_script(REPO / "bench" / "offset_evidence.py")
    bands, healthy = bench.evidence("e", store, settings, "paper")
    predictions = find_run(settings, store, "paper", "DCNN").predictions()
    for code in ("F2", "F8"):
        cls = CODES.index(code)
        observable = int(((predictions["truth"] == cls) & (predictions["label"] == cls)).sum())
        assert sum(r["windows"] for r in bands if r["class"] == code) == observable
    assert all(0.0 <= r["recall"] <= 1.0 for r in bands)
    fault_joint = {r.episode_id: int(r.spec["fault_joint"]) for r in store.dataset("paper").records}
    beside = [fault_joint[e] != j for e, j in zip(predictions["episode"].tolist(), predictions["joint"].tolist())]
    assert sum(r["healthy_windows"] for r in healthy) == int(((predictions["truth"] == CODES.index("F10")) &
                                                              np.array(beside)).sum())
    assert all(r["abs_offset_z_p50"] <= r["abs_offset_z_p99"] for r in healthy)


def test_the_restart_setting_reaches_the_residual_input_and_keys_its_own_cache(settings, store):
    """`--restart-jump-deg 0.1` (the shipped recipe) must build other windows than the tables made without it."""
    restarted = WindowStore(replace(settings, restart_jump_deg=0.1))
    assert restarted.spec("paper", "e").residual.estimator.restart_jump == pytest.approx(np.radians(0.1))
    assert store.spec("paper", "e").residual.estimator.restart_jump == 0.0
    assert restarted.key("paper", 512, "e") != store.key("paper", 512, "e")
    # the restarted estimate is the offset, so its observability may rule an offset out (as `train` sets it)
    assert restarted.observability("paper", 512).offset_rule_out
    assert not store.observability("paper", 512).offset_rule_out
    calibrations = sorted(p.name for p in (settings.cache / "calibration").glob("paper_residual_*.json"))
    assert len(calibrations) == 2 and sum(name.endswith("_restart0.1.json") for name in calibrations) == 1


def test_a_weight_averaged_dcnn_has_its_own_cache_directory_and_key(settings, store):
    """`--ema-decay` trains other DCNN runs: they must neither be served the default's nor overwrite it."""
    averaged = replace(settings, ema_decay=0.995)
    assert averaged.train_config("DCNN").ema_decay == 0.995 and averaged.train_config("SVM").ema_decay == 0.0
    assert run_name("DCNN", "e", 512, 3, recipe_tag=averaged.run_tag) == "dcnn_e_N512_s3_ema0.995"
    assert run_name("SVM", "e", 512, 3, recipe_tag=averaged.run_tag) == "svm_e_N512_s3"   # the SVM's is the same
    assert find_run(settings, store, "paper", "DCNN") is not None
    assert find_run(averaged, store, "paper", "DCNN") is None   # nothing trained with the average yet
    cli = load_script(REPO / "bench" / "compare_methods.py")
    for value in ("1", "-0.1", "nan"):
        with pytest.raises(SystemExit):
            cli.parse(["--stage", "seeds", "--ema-decay", value])


def test_the_cli_refuses_a_restart_step_that_is_not_an_angle(capsys):
    cli = load_script(REPO / "bench" / "compare_methods.py")
    for value in ("-0.1", "nan", "inf"):
        with pytest.raises(SystemExit):
            cli.parse(["--stage", "seeds", "--restart-jump-deg", value])
        assert "--restart-jump-deg must be a finite angle >= 0 degrees" in capsys.readouterr().err
    assert cli.parse(["--stage", "seeds", "--restart-jump-deg", "0.1"]).restart_jump_deg == 0.1
