"""generate_bags: scenario bags equal to the simulator's streams and schedule; the shipped bags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from replay_bags import rosbags_messages

from fault_monitor.bag import BagReader, read_bag
from fault_monitor.ros.fault_label import labels_by_joint, status_values
from fault_monitor.ros.stamps import level_int, parse_stamp
from fault_monitor.generate_bags import (README_BEGIN, README_END, SIM_EPOCH_NS, event_sample, load_scenario, main,
                                         readme_block, scenario_files, scenario_markdown, write_scenario_bag)
from fault_monitor.labels import FAULTS, HEALTHY
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / "bags"
MS = 1_000_000
SCENARIO = """\
description: test scenario
duration: 3.0
seed: 5
payload_kg: 1.0
faults:
  - {at: 0.5, joint: wrist1_joint, label: F6}
  - {at: 1.25, joint: upperArm_joint, label: F2, sensor_offset: 0.02}
  - {at: 2.0, joint: wrist1_joint, label: clear}
"""


def _expected_labels(scenario, t: float) -> dict[str, object]:
    labels = {name: HEALTHY for name in JOINT_NAMES}
    for event in scenario.schedule:
        if event.time_s <= t + 1e-9:
            labels[JOINT_NAMES[event.joint]] = event.fault.label
    return labels


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    path = tmp_path / "scenarios" / "three_seconds.yaml"
    path.parent.mkdir()
    path.write_text(SCENARIO)
    return path


def test_bag_holds_the_simulated_streams_and_the_schedule(scenario_file, tmp_path, capsys):
    out = tmp_path / "bags"
    assert main(["--out", str(out), "--workers", "1", str(scenario_file)]) == 0
    assert "three_seconds.mcap: 3 s" in capsys.readouterr().out
    scenario = load_scenario(scenario_file)
    got = rosbags_messages(out / "three_seconds.mcap")
    sim = ArmSimulator(scenario.sim_config(), schedule=list(scenario.schedule)).run(3000)
    for topic, fields in (("/joint_states", ("q_sensor", "v_sensor", "tau_meas")),
                          ("/joint_commands", ("q_ref", "qd_ref", "tau_cmd"))):
        messages = got[topic]
        assert len(messages) == 3000
        stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for _, m in messages]
        assert stamps == [SIM_EPOCH_NS + k * MS for k in range(3000)]
        assert [t for t, _ in messages] == stamps  # log time = stamp
        assert all(list(m.name) == list(JOINT_NAMES) for _, m in messages[::500])
        for attr, stream in zip(("position", "velocity", "effort"), fields):
            values = np.array([getattr(m, attr) for _, m in messages])
            assert np.array_equal(values, sim[stream]), (topic, attr)
    truth = got["/fault_truth"]
    samples = [(t - SIM_EPOCH_NS) // MS for t, _ in truth]
    assert samples == [0, 500, 1000, 1250, 2000]  # changes, plus every full second, once each
    for (stamp, msg), k in zip(truth, samples):
        assert [s.name for s in msg.status] == list(JOINT_NAMES)
        assert all(s.hardware_id == "aubo_i3" for s in msg.status)
        assert labels_by_joint(msg) == _expected_labels(scenario, k / 1000)
        levels = {s.name: level_int(s.level) for s in msg.status}
        for name, label in _expected_labels(scenario, k / 1000).items():
            assert levels[name] == (2 if label.is_fault else 0)
    at_1250 = {s.name: status_values(s) for s in truth[3][1].status}
    assert at_1250["upperArm_joint"]["sensor_offset"] == "0.02"
    assert parse_stamp(at_1250["upperArm_joint"]["since"]) == SIM_EPOCH_NS + 1250 * MS
    assert parse_stamp(at_1250["wrist1_joint"]["since"]) == SIM_EPOCH_NS + 500 * MS
    assert at_1250["wrist1_joint"]["actuator_offset"] == "1.2"  # 4 % of the 30 N m limit (nominal F6)
    assert parse_stamp(at_1250["shoulder_joint"]["since"]) == SIM_EPOCH_NS
    at_2000 = {s.name: status_values(s) for s in truth[4][1].status}
    assert at_2000["wrist1_joint"]["label"] == "F10"
    assert parse_stamp(at_2000["wrist1_joint"]["since"]) == SIM_EPOCH_NS + 2000 * MS
    with open(out / "three_seconds.mcap", "rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    assert "transient_local" in channels["/fault_truth"].metadata["offered_qos_profiles"]
    assert "depth: 100" in channels["/joint_states"].metadata["offered_qos_profiles"]
    _, report = read_bag(out / "three_seconds.mcap", topics=[])
    assert report.rosbag2_metadata()["custom_data"]["payload_kg"] == "1"   # what replay gives the residual model


def test_same_scenario_gives_the_same_bytes(scenario_file, tmp_path):
    scenario = load_scenario(scenario_file)
    paths = []
    for run in ("one", "two"):
        (tmp_path / run).mkdir()
        paths.append(write_scenario_bag(scenario, tmp_path / run / "s.mcap", duration_s=1.5).path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert [p.name for p in (tmp_path / "one").iterdir()] == ["s.mcap"]  # no scratch left
    _, report = read_bag(paths[0])
    assert report.rosbag2_metadata()["relative_file_paths"] == ["s.mcap"]


def test_several_scenarios_in_parallel_and_their_readme(tmp_path, capsys):
    for name, seed in (("first", 1), ("second", 2)):
        (tmp_path / f"{name}.yaml").write_text(f"duration: 0.3\nseed: {seed}\n"
                                               "faults: [{at: 0.1, joint: wrist2_joint, label: F4}]\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "README.md").write_text(f"# mine\n\n{README_BEGIN}\nold\n{README_END}\nkept\n")
    assert main(["--out", str(out), "--scenario-dir", str(tmp_path), "--workers", "2"]) == 0
    for name in ("first", "second"):
        _, report = read_bag(out / f"{name}.mcap")
        assert report.ok and report.messages["/joint_states"] == 300 and report.messages["/fault_truth"] == 2
    readme = (out / "README.md").read_text()
    assert readme.startswith("# mine\n") and readme.endswith(f"{README_END}\nkept\n") and "old" not in readme
    assert "| first.mcap | 0.3 s |" in readme and "| F4 actuator_gain | wrist2_joint | wrist2_joint |" in readme


@pytest.mark.parametrize("text, message", [
    ("duration: [1", "not valid YAML"),
    ("- 1\n", "expected a mapping"),
    ("duration: 1\nseed: 1\nspeed: 2\n", "unknown key(s) ['speed']"),
    ("seed: 1\n", "missing 'duration'"),
    ("duration: -1\nseed: 1\n", "duration must lie in"),
    ("duration: 1\nseed: yes\n", "'seed' must be an integer"),
    ("duration: 1\n", "'seed' must be an integer"),
    ("duration: 1\nseed: 1\nnoise_scale: -1\n", "noise_scale must be >= 0"),
    ("duration: 1\nseed: 1\npayload_kg: 5\n", "payload 5.0 kg outside"),
    ("duration: 2\nseed: 1\nfaults:\n  - {at: 2.0, joint: wrist1_joint, label: F6}\n", "is not before the end"),
    ("duration: 2\nseed: 1\nfaults:\n  - {at: 1.0, joint: wrist1_joint, label: F11}\n", "unknown fault label"),
    ("duration: 2\nseed: 1\nfaults:\n  - {at: 1.0, joint: elbow, label: F6}\n", "unknown joint 'elbow'"),
    ("duration: 2\nseed: 1\ntrajectory: {amplitude: [0.1, 0.1]}\n", "amplitude needs 6 values"),
    ("duration: 2\nseed: 1\ntrajectory: {frequency: [5, 5, 5, 5, 5, 5]}\n", "exceeds the velocity limit"),
    ("duration: 2\nseed: 1\ntrajectory: {speed: 1}\n", "'trajectory' must be a mapping"),
])
def test_bad_scenarios_are_refused_with_one_line(tmp_path, capsys, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["--out", str(tmp_path / "out"), str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"generate_bags: {path}") and message in err and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_bad_paths_and_arguments(tmp_path, capsys):
    assert main(["--out", str(tmp_path), str(tmp_path / "missing.yaml")]) == 2
    assert "cannot read the scenario" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["--out", str(tmp_path), "--scenario-dir", str(tmp_path / "empty")]) == 2
    assert "no scenario files" in capsys.readouterr().err
    for args in (["--duration", "0"], ["--compression-level", "0"], ["--workers", "0"], ["--workers", "-1"]):
        with pytest.raises(SystemExit) as exit_info:   # --workers 0 and -1 had been run as 1 worker (or all)
            main(["--out", str(tmp_path), *args])
        assert exit_info.value.code == 2
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--workers", "0"])
    assert "--workers must be >= 1" in capsys.readouterr().err
    (tmp_path / "a_file").write_text("")
    assert main(["--out", str(tmp_path / "a_file" / "bags")]) == 2
    assert "a_file is a file, not a directory" in capsys.readouterr().err


def test_event_sample_is_the_simulators():
    """generate_bags cuts its segments where ArmSimulator applies an event."""
    for t in (0.0, 0.5, 1.25, 2.0, 7.0001, 10.3, 19.5):
        k = event_sample(t)
        assert t <= k * 1e-3 + 1e-12 and not t <= (k - 1) * 1e-3 + 1e-12


# -- the shipped scenarios and bags ----------------------------------------------------
SHIPPED = [load_scenario(f) for f in scenario_files(BAGS / "scenarios")]
SENSOR_OFFSET_JOINTS = {"upperArm_joint", "foreArm_joint", "wrist1_joint"}


def test_shipped_scenarios_cover_every_class_on_two_joints():
    joints_of: dict[str, set[str]] = {}
    fault_to_fault = clear_then_other = False
    for scenario in SHIPPED:
        history: dict[str, list] = {}
        for event in scenario.schedule:
            joint = JOINT_NAMES[event.joint]
            history.setdefault(joint, []).append(event)
            joints_of.setdefault(event.fault.label.code, set()).add(joint)
        for joint, events in history.items():
            for before, after in zip(events, events[1:]):
                if before.fault.label.is_fault:
                    assert after.time_s - before.time_s >= 3.0, (scenario.name, joint, before.time_s)
                    fault_to_fault |= after.fault.label.is_fault and after.fault.label != before.fault.label
            labels = [e.fault.label for e in events]
            for a, b, c in zip(labels, labels[1:], labels[2:]):
                clear_then_other |= a.is_fault and not b.is_fault and c.is_fault and c != a
    for label in FAULTS:
        assert len(joints_of.get(label.code, ())) >= 2, f"{label.code} on {joints_of.get(label.code)}"
    for code in ("F2", "F8"):
        assert joints_of[code] <= SENSOR_OFFSET_JOINTS, f"{code} on {joints_of[code]}: unobservable there"
    assert fault_to_fault and clear_then_other
    assert any(not s.schedule for s in SHIPPED), "no healthy soak"


def test_readme_lists_every_bag_and_how_to_regenerate_it():
    readme = (BAGS / "README.md").read_text()
    assert "make bags" in readme and "generate_bags --out bags" in readme
    sizes, counts = {}, {}
    for scenario in SHIPPED:
        path = BAGS / f"{scenario.name}.mcap"
        sizes[scenario.name] = path.stat().st_size
        with open(path, "rb") as f:
            counts[scenario.name] = make_reader(f).get_summary().statistics.message_count
        assert scenario_markdown(scenario) in readme
    assert f"{README_BEGIN}\n\n{readme_block(SHIPPED, sizes, counts)}\n\n{README_END}" in readme, \
        "bags/README.md is stale: run `make bags`"


def test_shipped_bags_exist_fit_and_carry_their_schedules():
    total = 0
    for scenario in SHIPPED:
        path = BAGS / f"{scenario.name}.mcap"
        assert path.is_file(), f"{path} missing: run `make bags`"
        total += path.stat().st_size
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        assert counts["/joint_states"] == counts["/joint_commands"] == scenario.num_samples
        messages, report = read_bag(path, topics=["/fault_truth"])
        assert report.complete and not report.damage and not report.lost
        custom = report.rosbag2_metadata()["custom_data"]
        assert custom["scenario"] == scenario.name
        assert custom["payload_kg"] == f"{scenario.payload_kg:g}", f"{path}: no payload in its metadata: `make bags`"
        samples = [(m.log_time_ns - SIM_EPOCH_NS) // MS for m in messages]
        due = {0, *range(1000, scenario.num_samples, 1000)} | {event_sample(e.time_s) for e in scenario.schedule}
        assert set(samples) == due and samples == sorted(samples)
        for m, k in zip(messages, samples):
            assert labels_by_joint(m.decode()) == _expected_labels(scenario, k / 1000), (scenario.name, k)
    assert total < 20_000_000, f"shipped bags take {total / 1e6:.1f} MB, over the 20 MB budget"


@pytest.mark.parametrize("scenario", SHIPPED, ids=[s.name for s in SHIPPED])
def test_shipped_bags_are_what_the_code_generates(scenario, tmp_path):
    """The first 2 s of each bag, regenerated, equal the shipped ones: the bags are current."""
    head_ns = SIM_EPOCH_NS + 2000 * MS
    fresh, _ = read_bag(write_scenario_bag(scenario, tmp_path / "fresh.mcap", duration_s=2.0).path)
    shipped = []
    with BagReader(BAGS / f"{scenario.name}.mcap") as reader:
        for m in reader:
            if m.log_time_ns >= head_ns:
                break
            shipped.append(m)
    stale = f"bags/{scenario.name}.mcap is stale: run `make bags`"
    assert [(m.topic, m.log_time_ns) for m in shipped] == [(m.topic, m.log_time_ns) for m in fresh], stale
    for a, b in zip(shipped, fresh):
        x, y = a.decode(), b.decode()
        if a.topic == "/fault_truth":
            assert [status_values(s) for s in x.status] == [status_values(s) for s in y.status], stale
        else:
            for attr in ("position", "velocity", "effort"):
                assert np.allclose(getattr(x, attr), getattr(y, attr), rtol=0, atol=1e-9), stale
