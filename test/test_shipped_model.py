"""The shipped model (models/dcnn.pt).

Size, metadata, accuracy on data it never saw, and the monitor with it next to a running sim_joint.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import replace

import numpy as np
import pytest

from conftest import REPO, STARTUP_S, executable, load_script, wait_for

from fault_monitor.evaluate import evaluate, report_text
from fault_monitor.labels import CODES, HEALTHY
from fault_monitor.metrics import ceiling, observability_summary, observable_windows, summarize
from fault_monitor.model_io import class_powers, describe_operating_point, load_model
from fault_monitor.dataset import EpisodeRecord
from fault_monitor.observability import MODE, SIGNAL, hidden_modes, window_labels
from fault_monitor.windows import assign_visibility, episode_signals
from sim_joint.generate_dataset import generate, simulate
from sim_joint.protocols import generalization_episodes
from sim_joint.robot import JOINT_NAMES

UNSEEN_SEED = 20261212  # never used to generate training data (the shipped model: seed 1)
UNSEEN_EPISODES = 30

# Measured with the shipped model (dcnn-b615e3b8fa4f, the restarted sensor fit) at its class-wise
# operating point on these 30 episodes (`generate_dataset --protocol generalization --episodes 30
# --seed 20261212 --no-calibration --out D`, then `evaluate --data D --split all --hop 128`,
# 2026-12-25, F8 at 0.25: observable balanced 98.81 %, set accuracy 99.45 % at a mean set size 1.20,
# balanced 87.11 %, healthy windows 96.6 % F10; with F8 at 0.75, 2026-12-24: 98.69 / 99.45 / 87.11 /
# 96.6 %; the previous release, dcnn-797aa3710510: 98.44 / 98.81 / 86.44
# / 95.5 %; its weights at alpha 0.75 for every class: 96.5 / 97.0 / 85.1 / 98.4 %); the test guards
# against a regression below them, less a margin of 2-3 points (another backend or BLAS can move the
# windows at a class boundary). The healthy windows called a fault are neighbours of a fault that the
# tracker's holds keep unlabelled online (0 in bench_monitor). The targets and where they are
# missed: README "Targets: met and missed" and models/README.md.
MIN_OBSERVABLE_BALANCED = 0.96
MIN_SET_ACCURACY = 0.97
MAX_MEAN_SET_SIZE = 1.30
MIN_BALANCED = 0.85
MIN_HEALTHY_RECALL = 0.94


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_shipped_model_is_small_and_described(model):
    assert (REPO / "models" / "dcnn.pt").stat().st_size < 5e6
    meta = json.loads((REPO / "models" / "dcnn.json").read_text())
    assert meta["protocol"] == "generalization" and meta["dataset"]["seed"] != UNSEEN_SEED
    assert meta["input"]["kind"] == "residual" and model.spec.kind == "residual"
    assert meta["metrics"]["test"]["accuracy"] > 0.5
    assert (REPO / "models" / "README.md").exists()


@pytest.fixture(scope="module")
def unseen(tmp_path_factory):
    root = tmp_path_factory.mktemp("unseen")
    # No plant/model mismatch here, so no identification run: the URDF is the plant.
    generate("generalization", root / "d", seed=UNSEEN_SEED, num_episodes=UNSEEN_EPISODES, progress=False,
             calibration=False)
    return root / "d"


@pytest.fixture(scope="module")
def evaluated(model, unseen):
    """Return evaluate's (summary, windows, predicted) on the unseen episodes: computed once for the tests below."""
    return evaluate(model, unseen, split="all", hop=128)


def test_accuracy_on_a_generalization_dataset_never_used_in_training(evaluated):
    summary, windows, predicted = evaluated
    seen = summary["observability"]
    assert seen["observable_balanced_accuracy"] >= MIN_OBSERVABLE_BALANCED, seen
    assert seen["set_accuracy"] >= MIN_SET_ACCURACY, seen
    assert seen["mean_set_size"] <= MAX_MEAN_SET_SIZE, seen
    assert summary["balanced_accuracy"] >= MIN_BALANCED, summary["balanced_accuracy"]
    healthy = windows.truth == HEALTHY.index
    assert (predicted[healthy] == HEALTHY.index).mean() >= MIN_HEALTHY_RECALL


def test_evaluate_prints_the_balanced_ceiling_the_twins_set(evaluated):
    """The balanced figure is read against the best any classifier can reach on the same windows."""
    summary, windows, predicted = evaluated
    top = summary["observability"]["ceiling"]
    assert top == ceiling(windows.truth, windows.label, windows.joint)
    # Twins exist on these episodes (shoulder_joint's offsets), so the ceiling is below 100 and above the model.
    assert summary["balanced_accuracy"] <= top["balanced_accuracy"] < 1.0
    assert summarize(windows.truth, windows.label)["balanced_accuracy"] <= top["balanced_accuracy"]
    lines = report_text(summary).splitlines()
    assert f"balanced ceiling {100 * top['balanced_accuracy']:.2f} % (the best any classifier can reach where " \
           "twins look alike)" in lines


def test_evaluate_scores_the_windows_as_the_monitor_counts_them(model, evaluated):
    """Beside the network's word, the labels after the offsets each window's data exclude (window_label)."""
    summary, windows, predicted = evaluated
    counted = window_labels(predicted, windows.hidden)
    assert summary["monitor_window_labels"] == observability_summary(windows.truth, counted, windows.hidden)
    ruled_out = windows.hidden[:, MODE["sensor_offset_ruled_out"]].astype(bool)
    assert model.observability.offset_rule_out and ruled_out.any()    # the shipped model reads the rule-out
    changed = counted != predicted
    assert changed.any() and np.all(np.isin([CODES[i] for i in predicted[changed]], ["F2", "F8"]))
    read = summary["monitor_window_labels"]
    assert f"observable balanced {100 * read['observable_balanced_accuracy']:.2f} %, set accuracy " \
           f"{100 * read['set_accuracy']:.2f} %" in report_text(summary)


def test_monitor_next_to_sim_joint(tmp_path, ros_env, processes):
    """Two processes over DDS.

    Healthy -> F10 on every joint; a fault on one joint -> its label within the delay bound while the
    others stay F10; STALE when the stream stops.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from fault_monitor.ros.fault_label import labels_by_joint, status_values

    # The monitor's first window is full about 1 s after DDS discovery matched it with the

    from fault_monitor.ros.stamps import level_int, parse_stamp, time_ns
    # simulator (up to a few seconds under load), hence a late onset.
    onset_s, fault_joint, fault = 8.0, "wrist3_joint", "F7"
    schedule = tmp_path / "schedule.yaml"
    schedule.write_text(f"faults:\n  - {{at: {onset_s}, joint: {fault_joint}, label: {fault}}}\n")
    monitor = processes.start([executable("monitor")], ros_env)
    assert wait_for(lambda: "monitoring" in processes.output(monitor), STARTUP_S), processes.output(monitor)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    labels, truth = [], []
    try:
        node = rclpy.create_node("shipped_model_listener", context=context)
        node.create_subscription(DiagnosticArray, "fault_label", labels.append, 100)
        node.create_subscription(DiagnosticArray, "fault_truth", truth.append,
                                 QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        discovered = time.monotonic() + 30
        while not labels and time.monotonic() < discovered:  # the monitor's STALE messages: matched
            executor.spin_once(timeout_sec=0.05)
        sim = processes.start([executable("sim_joint"), "--ros-args", "-p", f"schedule:={schedule}",
                               "-p", "duration:=13.0"], ros_env)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sim.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        assert sim.returncode == 0, processes.output(sim)
        stop_seen = time.monotonic()
        while time.monotonic() - stop_seen < 3.0:
            executor.spin_once(timeout_sec=0.05)
    finally:
        rclpy.try_shutdown(context=context)
    onsets = [parse_stamp(status_values(s)["since"]) for m in truth for s in m.status
              if s.name == fault_joint and status_values(s)["label"] == fault]
    assert onsets, "the injected fault never appeared on /fault_truth"
    onset = onsets[0]
    classified = [(time_ns(m.header.stamp), labels_by_joint(m)) for m in labels if level_int(m.status[0].level) != 3]
    before = [lab for t, lab in classified if onset - 2.0e9 <= t < onset - 0.2e9]
    wrong = " ".join(f"{(t - onset) / 1e9:.2f}:{j}={l.code if l else None}" for t, lab in classified
                     if onset - 2.0e9 <= t < onset - 0.2e9 for j, l in lab.items() if l is None or l.code != "F10")
    assert before and not wrong, f"healthy arm: every joint should be F10 before the fault ({wrong[:300]})"
    after = [(t, lab) for t, lab in classified if t >= onset]
    hit = [t for t, lab in after if lab[fault_joint] is not None and lab[fault_joint].code == fault]
    assert hit and (hit[0] - onset) / 1e9 <= 1.5, f"{fault} on {fault_joint} not labelled within 1.5 s"
    others = {l.code for t, lab in after for j, l in lab.items() if j != fault_joint and l is not None}
    assert others == {"F10"}, f"bystanders labelled {others - {'F10'}}"
    assert any(all(level_int(s.level) == 3 for s in m.status) for m in labels[-20:]), "no STALE after the stop"


@pytest.fixture
def bench_script(monkeypatch):
    """Return an importer of bench/<name>.py (the bench scripts import their common.py from bench/)."""
    monkeypatch.syspath_prepend(str(REPO / "bench"))
    return lambda name: load_script(REPO / "bench" / f"{name}.py")


def test_offset_episodes_accounts_for_every_offset_window(model, evaluated, bench_script):
    """bench/offset_episodes.py: one row per F2 episode, its windows and observable recall as evaluate scores them."""
    bench = bench_script("offset_episodes")
    _, windows, predicted = evaluated    # what the bench's episode_rows computes: evaluate's windows and labels
    for code in bench.OFFSET_CLASSES:
        target = CODES.index(code)
        rows = bench.offset_rows(model, windows, predicted, list(JOINT_NAMES), code)
        offset = windows.truth == target
        observable = offset & observable_windows(windows.truth, windows.hidden)
        assert rows and sum(r["windows"] for r in rows) == int(offset.sum()), code
        assert sum(r["observable"] for r in rows) == int(observable.sum()), code
        right = sum(round(r["observable recall %"] * r["observable"] / 100) for r in rows if r["observable"])
        assert right == int((predicted[observable] == target).sum()), code
        assert all(r["model"] == model.model_id and r["joint"] in JOINT_NAMES and r["class"] == code for r in rows)
        assert {r["operating point"] for r in rows} == {describe_operating_point(model.meta["operating_point"])}


def test_operating_point_search_scores_as_evaluate_does(model, evaluated, bench_script):
    """bench/operating_point_search.py: at the model's own point evaluate's figures, at another that point's labels."""
    bench = bench_script("operating_point_search")
    summary, windows, predicted = evaluated
    logits = bench.network_logits(model, windows)
    f8_power = class_powers(model.meta["operating_point"])[CODES.index("F8")]
    grid = bench.parse_vary([f"F8={f8_power},0"])
    own, moved = bench.points(model.meta["operating_point"], grid)
    settle = model.observability.offset_rule_out_settle_s
    row = bench.score(windows, logits, own, model.path, settle)
    seen, counted = summary["observability"], summary["monitor_window_labels"]
    assert row["counted_observable_balanced_%"] == round(100 * counted["observable_balanced_accuracy"], 3)
    assert row["counted_set_accuracy_%"] == round(100 * counted["set_accuracy"], 2)
    assert row["rule_out_settle_s"] == settle
    assert row["observable_balanced_%"] == round(100 * seen["observable_balanced_accuracy"], 2)
    assert row["balanced_%"] == round(100 * summary["balanced_accuracy"], 2)
    assert row["set_accuracy_%"] == round(100 * seen["set_accuracy"], 2)
    assert row["healthy_arm_claims"] == summary["healthy_claims"]["healthy_arm"]["called_a_fault"]
    assert row["point"] == describe_operating_point(model.meta["operating_point"])
    # F8 at power 0: its log prior no longer enters, the other classes' do (the same network, one prior moved).
    shifted = model.log_prior.copy()
    shifted[CODES.index("F8")] = 0.0
    expected = (logits + shifted).argmax(1)
    row = bench.score(windows, logits, moved, model.path, settle)
    f8 = (windows.truth == CODES.index("F8")) & observable_windows(windows.truth, windows.hidden)
    assert row["F8_%"] == round(100 * float((expected[f8] == CODES.index("F8")).mean()), 1)
    assert "(F8 0)" in row["point"]
    # --settle recomputes the hidden modes: waiting forever, no window's offset is ruled out
    waiting = copy.copy(windows)
    waiting.hidden, waiting.label = windows.hidden.copy(), windows.label.copy()   # the fixture's stay as they are
    assign_visibility(waiting, replace(model.observability, offset_rule_out_settle_s=1e6))
    assert not waiting.hidden[:, MODE["sensor_offset_ruled_out"]].any()
    assert bench.score(waiting, logits, own, model.path, 1e6)["rule_out_settle_s"] == 1e6


@pytest.mark.parametrize("script, args, expected", [
    ("offset_episodes", ["--data", "{tmp}/none"], "none: no dataset.json"),
    ("offset_episodes", ["--data", "{unseen}", "--models", "{tmp}/none.pt"], "none.pt: model file not found"),
    ("offset_episodes", ["--hop", "0"], "--hop must be >= 1"),
    ("offset_episodes", ["--alphas", "0", "nan"], "--alphas must lie in [0, 4], got nan"),
    ("offset_episodes", ["--tag", "../elsewhere"], "letters, digits, '_', '.' and '-' only"),   # a file name part
    ("operating_point_search", ["--vary", "F8=0.25", "--data", "{tmp}/none"], "none: no dataset.json"),
    ("operating_point_search", ["--vary", "F8=0.25", "--data", "{unseen}", "--model", "{tmp}/none.pt"],
     "none.pt: model file not found"),
    ("operating_point_search", ["--vary", "F8=0.25", "--hop", "0"], "--hop must be >= 1"),
    ("operating_point_search", ["--vary", "F8"], "expected CODE=P1,P2,..."),
    ("operating_point_search", ["--vary", "F11=0.25"], "expected CODE=P1,P2,..."),
    ("operating_point_search", ["--vary", "F8=0.25,nan"], "powers must lie in [0, 4]"),
    ("operating_point_search", ["--vary", "F8=5"], "powers must lie in [0, 4]"),
    ("operating_point_search", ["--vary", "F8=0.25", "F8=0.5"], "names F8 twice"),
    ("operating_point_search", [], "give --vary, --settle or both"),
    ("operating_point_search", ["--settle", "0,-1"], "seconds must be finite and >= 0"),
    ("operating_point_search", ["--settle", "0,nan"], "seconds must be finite and >= 0"),
    ("operating_point_search", ["--settle", "two"], "expected S1,S2,... seconds"),
])
def test_bench_scripts_refuse_bad_input_by_name(tmp_path, capsys, unseen, bench_script, script, args, expected):
    with pytest.raises(SystemExit) as exit_info:
        bench_script(script).main([a.format(tmp=tmp_path, unseen=unseen) for a in args])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and expected in err and "Traceback" not in err, err


def test_a_restarted_fit_reads_a_real_offset_small_until_it_settles(model):
    """Unseen episode 20 (seed 20261215): a 1.38 deg wrist1 F8 that the rule-out took, at once, for 8 windows.

    The restarted fit reads the offset at half its size with a small standard error for about a
    second; the shipped wait (3 s after the restart) keeps every window of that second from being
    ruled out, where ruling out at once takes some (README, "An offset ruled out too early").
    """
    spec = generalization_episodes(20261215, 100)[20]
    assert spec.label == "F8" and spec.fault_joint == 3 and spec.fault.sensor_offset == pytest.approx(0.0241, abs=1e-4)
    arrays = simulate(spec)
    signals = episode_signals(EpisodeRecord(spec.to_dict(), ""), arrays, model.spec, JOINT_NAMES)[3]   # (C, T)
    onset = int(round(spec.onset_s * 1000))
    offset = signals[SIGNAL["offset_z"]] * signals[SIGNAL["offset_std"]]
    early = np.degrees(np.abs(offset[onset + 400: onset + 1000]))
    assert early.max() < 1.0, early.max()                                   # a 1.38 deg offset read under 1 deg
    assert np.degrees(np.abs(offset[onset + 2000: onset + 3000])).min() > 1.0     # settled: the offset
    starts = np.arange(onset + 64, onset + 1200, 64)                        # windows after the step, within 3 s
    windows = np.stack([signals[:, s: s + model.window] for s in starts])
    joint = np.full(len(starts), 3)
    at_once = replace(model.observability, offset_rule_out_settle_s=0.0)
    ruled_out = MODE["sensor_offset_ruled_out"]
    assert hidden_modes(windows, joint, True, at_once)[:, ruled_out].any()
    assert model.observability.offset_rule_out_settle_s == 3.0
    assert not hidden_modes(windows, joint, True, model.observability)[:, ruled_out].any()


def test_the_sensor_fit_trace_prints_the_fit_and_refuses_bad_choices_by_name(unseen, capsys):
    tool = load_script(REPO / "tools" / "sensor_fit_trace.py")
    assert tool.main(["--data", str(unseen), "--episode", "0", "--joint", "wrist1_joint", "--after", "0.3"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("episode 0: ") and "fit_age s" in out[1] and len(out) == 2 + 5
    for args, expected in ((["--joint", "elbow"], "--joint 'elbow': the dataset's joints are shoulder_joint"),
                           (["--episode", "999"], "--episode 999: not in"),
                           (["--every", "0"], "--every must be >= 1 ms")):
        with pytest.raises(SystemExit) as refused:
            tool.main(["--data", str(unseen), "--episode", "0", "--joint", "wrist1_joint", *args])
        err = capsys.readouterr().err
        assert refused.value.code == 2 and expected in err and "Traceback" not in err, err


def test_the_set_misses_tool_counts_the_misses_set_accuracy_counts(evaluated, unseen, capsys):
    """Its totals are evaluate's own (both readings), split by age without losing a window."""
    summary, windows, predicted = evaluated
    tool = load_script(REPO / "tools" / "set_misses.py")
    lines = tool.miss_lines(windows, predicted, list(JOINT_NAMES))
    fault = int((windows.truth != HEALTHY.index).sum())
    for reading, read in (("the network's word", summary["observability"]),
                          ("as the monitor counts", summary["monitor_window_labels"])):
        head = next(i for i, line in enumerate(lines) if line.startswith(reading))
        misses = int(lines[head].split(":")[1].split()[0])
        assert misses == round((1 - read["set_accuracy"]) * fault), (lines[head], read["set_accuracy"])
        bands = lines[head + 1: head + len(tool.AGE_EDGES_S)]
        assert sum(int(b.split(":")[1].split()[0]) for b in bands) == misses          # every miss in one band
        assert sum(int(b.split("of")[1].split()[0]) for b in bands) == fault          # every fault window too
    for args, expected in ((["--hop", "0"], "--hop must be >= 1"), (["--data", "/nonexistent"], "no dataset.json")):
        with pytest.raises(SystemExit) as refused:
            tool.main(["--data", str(unseen), *args])
        err = capsys.readouterr().err
        assert refused.value.code == 2 and expected in err and "Traceback" not in err, err
