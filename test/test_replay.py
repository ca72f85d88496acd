"""replay: the monitor's own pipeline over bags; damaged, foreign and reference-less bags; live mode."""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest

from conftest import STARTUP_S, executable, wait_for
from model_fixtures import write_untrained_model
from replay_bags import replay_in_process, write_bag

from fault_monitor.bag import BagWriter, read_bag
from fault_monitor.identification import Calibration, nominal_parameters
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.ros.fault_label import FAULT_LABEL_KEYS, status_values
from sim_joint.messages import joint_state
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
FOREIGN = [f"joint_{i}" for i in range(1, 7)]


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt")


@pytest.fixture(scope="module")
def streams():
    return ArmSimulator(SimConfig(seed=3)).run(2000)


class Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


@pytest.fixture
def run(capsys):
    """Run replay's main() in this process (the subprocess start-up is tested once, below)."""
    replay = replay_in_process(capsys)
    return lambda args: Result(*replay(*args))


def report_of(out_mcap):
    return json.loads(out_mcap.with_suffix(".report.json").read_text())


def test_the_executable_runs(tmp_path, streams, model_path):
    bag = write_bag(tmp_path / "in.mcap", streams, n=600)
    result = subprocess.run([executable("replay"), str(bag), "--model", str(model_path), "--no-output"],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "replay of" in result.stdout and "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == [bag]   # --no-output writes nothing


def test_offline_replay_runs_the_monitor_pipeline_and_writes_everything(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "in.mcap", streams)
    out = tmp_path / "out.mcap"
    result = run([bag, "--model", model_path, "--out", out])
    assert result.returncode == 0, result.stderr
    messages, report = read_bag(out)
    assert report.complete
    counts = report.messages
    assert counts["/joint_states"] == counts["/joint_commands"] == 2000
    assert counts["/fault_label"] == 39  # every 50 ms of sensor time (the first ones: insufficient data)
    assert counts["/diagnostics"] >= 1
    label = next(m for m in messages if m.topic == "/fault_label").decode()
    assert tuple(status_values(label.status[0])) == FAULT_LABEL_KEYS
    summary = report_of(out)
    assert summary["streams"]["joint_states"]["counters"]["samples"] == 2000 * 6
    assert summary["hops"]["total"] == 39
    assert (tmp_path / "out.timeline.png").stat().st_size > 10_000
    assert "replay of" in result.stdout


def test_truncated_bag_is_read_up_to_the_break(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "in.mcap", streams)
    data = bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    result = run([cut, "--model", model_path, "--out", tmp_path / "o.mcap"])
    assert result.returncode == 0, result.stderr
    assert "INCOMPLETE" in result.stdout
    summary = report_of(tmp_path / "o.mcap")
    assert not summary["read"]["complete"] and summary["read"]["damage"]
    assert 0 < summary["streams"]["joint_states"]["messages"] < 2000


def test_corrupted_chunk_is_skipped_and_reported(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "in.mcap", streams)
    data = bytearray(bag.read_bytes())
    middle = len(data) // 2
    data[middle: middle + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    result = run([bad, "--model", model_path, "--out", tmp_path / "o.mcap"])
    assert result.returncode == 0, result.stderr
    summary = report_of(tmp_path / "o.mcap")
    assert summary["read"]["damage"] and "damage at byte" in result.stdout
    counters = summary["streams"]["joint_states"]["counters"]
    assert counters["messages"] < 2000 and counters["gaps"] >= 1


def test_nothing_usable_gives_a_non_zero_exit(tmp_path, model_path, run, monkeypatch):
    monkeypatch.chdir(tmp_path)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a bag at all")
    result = run([junk, "--model", model_path])
    assert result.returncode == 1 and "replay:" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "replay_out").exists()   # a failed replay leaves nothing behind
    missing = run([tmp_path / "none.mcap", "--model", model_path])
    assert missing.returncode == 1 and "no such file" in missing.stderr


def test_bad_options_are_refused(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "b.mcap", streams, n=10)
    robot = build_robot_model(None, JOINT_NAMES, RobotParameters())
    paired_otherwise = tmp_path / "lead1.json"       # identified with the other pairing than the model's (0)
    Calibration(nominal_parameters(robot), robot.friction.copy(), np.asarray(robot.model.armature).copy(),
                tuple(JOINT_NAMES), 1, torque_lead=1).save(paired_otherwise)
    for args, expected in ((["--live", "--speed", "0"], "--speed must be a finite number > 0"),
                           (["--live", "--wait-for-subscribers", "-1"],
                            "--wait-for-subscribers must be a finite number >= 0"),
                           (["--joint-map", "a"], "expected FROM:=TO"),
                           (["--joint-map", "a:=shoulder_joint", "--joint-map", "b:=shoulder_joint"],
                            "several bag joints map to shoulder_joint"),
                           (["--payload", "-1"], "--payload must be a finite mass"),
                           (["--payload", "7"], "outside the arm's rating"),
                           (["--joints", "a,b"], "--joints: 2 joints given; the model diagnoses 6"),
                           (["--threads", "0"], "--threads must be >= 1"),   # was a torch RuntimeError
                           (["--live", "--speed", "nan"], "--speed must be a finite number > 0"),
                           (["--live", "--wait-for-subscribers", "nan"], "--wait-for-subscribers must be"),
                           (["--alpha", "nan"], "--alpha must lie in [0, 4], got nan"),
                           (["--alpha", "5"], "--alpha must lie in [0, 4], got 5.0"),
                           (["--live", "--alpha", "0.5"], "--alpha applies offline"),
                           (["--calibration", str(paired_otherwise)], "identified with torque_lead 1, the model pairs "
                            "torque and state with torque_lead 0")):
        result = run([bag, "--model", model_path, "--no-output", *args])
        assert result.returncode == 1 and expected in result.stderr, (args, result.stderr)
        assert "Traceback" not in result.stderr


CLASS_WISE_POINT = {"class_prior": [0.02] * 9 + [0.82], "alpha": 0.75, "class_alpha": [0.75, 0.25] + [0.75] * 8}


def weighted_copy(model_path, tmp_path):
    """Write a copy of the test model with a class-wise operating point: "0.75 (F2 0.25)"."""
    weighted = tmp_path / "weighted.pt"
    weighted.write_bytes(model_path.read_bytes())
    meta = json.loads(model_path.with_suffix(".json").read_text()) | {"operating_point": CLASS_WISE_POINT}
    weighted.with_suffix(".json").write_text(json.dumps(meta))
    return weighted


def test_alpha_labels_the_bag_at_that_operating_point(tmp_path, streams, model_path, run):
    """--alpha is the monitor's operating_point_alpha for a replay; the report says which one labelled the bag."""
    bag = write_bag(tmp_path / "b.mcap", streams, n=600)
    without = run([bag, "--model", model_path, "--no-output", "--alpha", "0.5"])
    assert without.returncode == 1 and "no operating_point" in without.stderr and "Traceback" not in without.stderr
    weighted = weighted_copy(model_path, tmp_path)
    for args, alpha, point in (([], 0.75, "0.75 (F2 0.25)"), (["--alpha", "0"], 0.0, "0")):
        out = tmp_path / f"out_{alpha}.mcap"
        assert run([bag, "--model", weighted, "--out", out, *args]).returncode == 0
        assert report_of(out)["model"]["alpha"] == alpha and report_of(out)["model"]["operating_point"] == point


def test_alpha_labels_one_replay_and_leaves_the_callers_model_as_it_was(tmp_path, streams, model_path):
    """replay_offline moved the model it was given to --alpha: the caller's next replay labelled at that point too."""
    from fault_monitor.model_io import load_model
    from fault_monitor.replay import ReplayOptions, replay_offline
    bag = write_bag(tmp_path / "b.mcap", streams, n=600)
    weighted = weighted_copy(model_path, tmp_path)
    model = load_model(weighted)
    prior = model.log_prior.copy()
    at_zero, _ = replay_offline(bag, model, ReplayOptions(alpha=0.0, timeline=False))
    again, _ = replay_offline(bag, model, ReplayOptions(timeline=False))
    assert at_zero.model["operating_point"] == "0" and again.model["operating_point"] == "0.75 (F2 0.25)"
    assert model.meta["operating_point"] == CLASS_WISE_POINT and (model.log_prior == prior).all()


def test_fleet_refuses_workers_below_one(tmp_path, streams, model_path, run):
    """--workers 0 was read as "the default" (all cores) and -1 was refused: both are refused now."""
    bags = [write_bag(tmp_path / f"{name}.mcap", streams, n=10) for name in ("a", "b")]
    for workers in ("0", "-1"):
        result = run([*bags, "--model", model_path, "--no-output", "--workers", workers])
        assert result.returncode == 1 and "--workers must be >= 1" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr


def test_bag_without_reference_is_diagnosed_sensor_side(tmp_path, streams, model_path, run):
    """The residual input classifies the sensor side alone and the report says what that means."""
    bag = write_bag(tmp_path / "noref.mcap", streams, with_commands=False)
    result = run([bag, "--model", model_path, "--out", tmp_path / "o.mcap", "--confidence-threshold", "0"])
    assert result.returncode == 0, result.stderr
    assert "no /joint_commands: sensor-side diagnosis only; actuator faults cannot be claimed" in result.stdout
    assert "no fault claims" not in result.stdout
    summary = report_of(tmp_path / "o.mcap")
    assert summary["windows"]["sensor_only"] == summary["windows"]["classified"] > 0
    messages, _ = read_bag(tmp_path / "o.mcap", topics=["/fault_label"])
    states = {status_values(s)["state"] for s in messages[-1].decode().status}
    assert states == {"sensor_only"}


def test_bag_without_reference_makes_no_claims_with_an_eq12_model(tmp_path, streams, run):
    model = write_untrained_model(tmp_path / "fused.pt", kind="two_channel")
    bag = write_bag(tmp_path / "noref.mcap", streams, with_commands=False)
    result = run([bag, "--model", model, "--out", tmp_path / "o.mcap"])
    assert result.returncode == 0, result.stderr
    assert "no reference" in result.stdout and "no fault claims" in result.stdout
    messages, _ = read_bag(tmp_path / "o.mcap", topics=["/fault_label"])
    assert messages and all(s.message.startswith("no reference") for s in messages[-1].decode().status)


def test_foreign_topic_and_joint_names_are_mapped(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "robot.mcap", streams, names=FOREIGN, states="/robot/joint_states",
                    commands="/robot/joint_trajectory_controller/reference")
    unmapped = run([bag, "--model", model_path, "--no-output"])
    assert unmapped.returncode == 1 and "--topic-map" in unmapped.stderr
    joint_args = [a for src, dst in zip(FOREIGN, JOINT_NAMES) for a in ("--joint-map", f"{src}:={dst}")]
    topic_args = ["--topic-map", "/robot/joint_states:=/joint_states",
                  "--topic-map", "/robot/joint_trajectory_controller/reference:=/joint_commands"]
    without_joints = run([bag, "--model", model_path, "--no-output", *topic_args])
    assert "--joint-map" in without_joints.stdout
    mapped = run([bag, "--model", model_path, "--out", tmp_path / "o.mcap", *topic_args, *joint_args])
    assert mapped.returncode == 0, mapped.stderr
    summary = report_of(tmp_path / "o.mcap")
    assert summary["streams"]["joint_states"]["counters"]["samples"] == 2000 * 6
    assert summary["windows"]["classified"] > 0
    assert list(summary["labels"]["changes"]) == list(JOINT_NAMES)   # named back with the monitored names
    messages, _ = read_bag(tmp_path / "o.mcap", topics=["/fault_label"])
    assert [s.name for s in messages[-1].decode().status] == list(JOINT_NAMES)


def test_non_monotonic_stamps_are_counted(tmp_path, streams, model_path, run):
    path = tmp_path / "jumpy.mcap"
    with BagWriter(path) as bag:
        for k in range(1200):
            j = k + 1 if k % 200 == 100 else k - 1 if k % 200 == 101 else k  # swapped pairs
            stamp = T0 + j * MS
            bag.write("/joint_states", joint_state(list(JOINT_NAMES), stamp, streams["q_sensor"][j],
                                                   streams["v_sensor"][j], streams["tau_meas"][j]), T0 + k * MS)
            bag.write("/joint_commands", joint_state(list(JOINT_NAMES), stamp, streams["q_ref"][j],
                                                     streams["qd_ref"][j], streams["tau_cmd"][j]), T0 + k * MS)
    result = run([path, "--model", model_path, "--out", tmp_path / "o.mcap"])
    assert result.returncode == 0
    summary = report_of(tmp_path / "o.mcap")
    assert summary["streams"]["joint_states"]["counters"]["out_of_order"] == 6
    assert "out of order 6" in result.stdout
    assert summary["streams"]["joint_states"]["measured_rate_hz"] == 1000.0   # swaps do not disturb the rate


def test_live_replay_feeds_a_running_monitor(tmp_path, streams, model_path, ros_env, processes):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from fault_monitor.ros.qos import FAULT_LABEL_QOS

    bag = write_bag(tmp_path / "live.mcap", streams)
    monitor = processes.start([executable("monitor"), "--ros-args", "-p", f"model_path:={model_path}"], ros_env)
    assert wait_for(lambda: "monitoring" in processes.output(monitor), STARTUP_S), processes.output(monitor)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("live_listener", context=context)
        labels = []
        # transient local as the monitor publishes it: a listener matched late still gets the history
        node.create_subscription(DiagnosticArray, "fault_label", labels.append, FAULT_LABEL_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + STARTUP_S   # matched before the 2 s bag plays
        while time.monotonic() < deadline and not node.count_publishers("fault_label"):
            executor.spin_once(timeout_sec=0.1)
        # the player waits for the monitor's subscriptions before its first message
        player = processes.start([executable("replay"), str(bag), "--live", "--speed", "1.0"], ros_env)
        deadline = time.monotonic() + STARTUP_S
        while time.monotonic() < deadline and not any(status_values(m.status[0])["raw_label"] for m in labels):
            executor.spin_once(timeout_sec=0.1)
        assert any(status_values(m.status[0])["raw_label"] for m in labels), processes.output(player)
        assert player.wait(timeout=STARTUP_S) == 0
    finally:
        rclpy.try_shutdown(context=context)
