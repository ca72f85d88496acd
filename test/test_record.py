"""`record` end to end: a real recorder process, a real publisher, real signals."""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from mcap.exceptions import McapError
from mcap.stream_reader import StreamReader
from mcap.records import Message
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader, AnyReaderError
from sensor_msgs.msg import JointState

from conftest import STARTUP_S, executable, wait_for

from fault_monitor.bag import BagError, read_bag
from fault_monitor.ros.fault_label import TruthEntry, fault_truth_message, status_values
from fault_monitor.labels import get_label
from sim_joint.messages import joint_state
from sim_joint.interface import TRUTH_QOS
from sim_joint.robot import JOINT_NAMES

COUNT = 200
T0 = 1_700_000_000_000_000_000


def _state(k: int) -> JointState:
    rng = np.random.default_rng(k)
    return joint_state(list(JOINT_NAMES), T0 + k * 1_000_000, rng.normal(size=6), rng.normal(size=6),
                       rng.normal(size=6))


def _truth() -> DiagnosticArray:
    entries = [TruthEntry(joint=name, label=get_label("F3" if j == 2 else "F10"), since_ns=T0)
               for j, name in enumerate(JOINT_NAMES)]
    return fault_truth_message(entries, "aubo_i3", T0)


@pytest.fixture
def publisher_node(rclpy_context):
    """Yield the test's publishing node, destroyed even when the test fails.

    A failed test's traceback keeps its frame (and a node created there) alive, and a transient-local
    publisher left behind is seen by the next test that reuses the ROS domain (its /fault_truth recorded
    twice).
    """
    node = Node("test_publisher", context=rclpy_context)
    yield node
    node.destroy_node()


def recorded(out) -> dict[str, int]:
    """Messages per topic in the recorder's file so far (its complete chunks; {} before the first)."""
    try:
        return read_bag(out)[1].messages
    except BagError:   # not yet a file, or an empty one
        return {}


def _record_and_publish(node, processes, ros_env, out, extra=()):
    """Start `record`, publish on `node` once it subscribes, and wait until the file holds it all.

    Chunks of 0.2 s: the wait reads the file while it is written, so these tests check the stop
    itself; what the drain saves is test_a_stop_right_after_a_burst_writes_what_had_been_sent's.
    """
    proc = processes.start([executable("record"), "-o", str(out), "/joint_states", "/fault_truth",
                            "--chunk-seconds", "0.2", *extra], ros_env, name="record")
    states = node.create_publisher(JointState, "/joint_states",
                                   QoSProfile(depth=COUNT, reliability=ReliabilityPolicy.RELIABLE))
    truth = node.create_publisher(DiagnosticArray, "/fault_truth", TRUTH_QOS)
    truth.publish(_truth())  # before the recorder subscribes: it must get it as a late joiner
    subscribed = wait_for(lambda: states.get_subscription_count() and truth.get_subscription_count(), STARTUP_S)
    assert subscribed, f"record never subscribed:\n{processes.output(proc)}"
    assert proc.poll() is None
    for k in range(COUNT):
        states.publish(_state(k))
        time.sleep(0.002)
    expected = {"/joint_states": COUNT, "/fault_truth": 1}
    assert wait_for(lambda: recorded(out) == expected, STARTUP_S), f"{recorded(out)}\n{processes.output(proc)}"
    return proc


def _check_states(states: list) -> None:
    assert len(states) == COUNT
    for k, msg in enumerate(states):
        sent = _state(k)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sent.header.stamp.sec, sent.header.stamp.nanosec)
        assert list(msg.name) == list(sent.name)
        assert np.array_equal(np.asarray(msg.position), np.asarray(sent.position))
        assert np.array_equal(np.asarray(msg.effort), np.asarray(sent.effort))


@pytest.mark.parametrize("stop_signals", [[signal.SIGINT], [signal.SIGTERM], [signal.SIGINT, signal.SIGINT]],
                         ids=["SIGINT", "SIGTERM", "SIGINT twice"])
def test_stopped_by_signal_writes_a_complete_bag(publisher_node, processes, ros_env, tmp_path, stop_signals):
    out = tmp_path / "run.mcap"
    proc = _record_and_publish(publisher_node, processes, ros_env, out)
    for stop_signal in stop_signals:
        proc.send_signal(stop_signal)
        time.sleep(0.02)
    assert proc.wait(timeout=15) == 0, processes.output(proc)
    assert f"wrote {COUNT + 1} messages" in processes.output(proc)
    with AnyReader([out]) as reader:
        got: dict[str, list] = {}
        log_times = []
        for connection, timestamp, raw in reader.messages():
            got.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
            log_times.append(timestamp)
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    _check_states(got["/joint_states"])
    assert [status_values(s) for s in got["/fault_truth"][0].status] == [status_values(s) for s in _truth().status]
    assert log_times == sorted(log_times) and abs(log_times[-1] - time.time_ns()) < 60e9  # receive times, now
    assert qos["/fault_truth"][0].durability.name == "TRANSIENT_LOCAL"
    assert qos["/joint_states"][0].reliability.name == "RELIABLE"
    _, report = read_bag(out)
    assert report.ok and report.rosbag2_metadata()["message_count"] == COUNT + 1


def test_killed_recorder_leaves_a_bag_readable_up_to_its_last_chunk(publisher_node, processes, ros_env, tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _record_and_publish(publisher_node, processes, ros_env, out)   # ... until the file holds it all
    proc.kill()
    proc.wait(timeout=10)
    assert "subscribed to /fault_truth (diagnostic_msgs/msg/DiagnosticArray, 1 publisher)" in processes.output(proc)
    messages, report = read_bag(out)
    assert not report.complete and report.bytes_lost == 0 and "did not finish" in report.error
    _check_states([m.decode() for m in messages if m.topic == "/joint_states"])
    assert report.messages == {"/joint_states": COUNT, "/fault_truth": 1}
    with pytest.raises(AnyReaderError, match="magic"):  # no footer: the independent reader refuses the file
        with AnyReader([out]):
            pass
    # the mcap package's streaming reader sees the same messages before the file ends
    streamed = 0
    with open(out, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                streamed += isinstance(record, Message)
        except (McapError, EOFError, ValueError):
            pass
    assert streamed == COUNT + 1


def test_a_latched_topic_gets_one_sample_per_publisher(rclpy_context, publisher_node, processes, ros_env, tmp_path):
    """Two transient-local publishers of /fault_truth (a node left over from another run, say).

    The recorder subscribes once and records each publisher's latched sample exactly once.
    """
    other = Node("leftover_publisher", context=rclpy_context)
    try:
        other.create_publisher(DiagnosticArray, "/fault_truth", TRUTH_QOS).publish(_truth())
        publisher_node.create_publisher(DiagnosticArray, "/fault_truth", TRUTH_QOS).publish(_truth())
        out = tmp_path / "latched.mcap"
        proc = processes.start([executable("record"), "-o", str(out), "/fault_truth"], ros_env, name="record")
        subscribed = wait_for(lambda: "subscribed to /fault_truth" in processes.output(proc), STARTUP_S)
        assert subscribed, processes.output(proc)
        # delivery of the latched samples (a publisher discovered later still delivers its own)
        assert wait_for(lambda: recorded(out) == {"/fault_truth": 2}, STARTUP_S), recorded(out)
        time.sleep(1.0)   # and no third one comes
        assert processes.stop(proc) == 0, processes.output(proc)
    finally:
        other.destroy_node()
    assert processes.output(proc).count("subscribed to /fault_truth") == 1
    _, report = read_bag(out)
    assert report.messages == {"/fault_truth": 2}


def test_a_signal_after_the_stop_does_not_kill_the_recorder(publisher_node, processes, ros_env, tmp_path):
    """SIGINT, then SIGINTs for as long as the process lives: still exit status 0 (not -2, not a KeyboardInterrupt).

    This holds because a stopped node keeps the stop signals ignored until exit.
    """
    out = tmp_path / "late.mcap"
    proc = _record_and_publish(publisher_node, processes, ros_env, out)
    proc.send_signal(signal.SIGINT)
    while proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        time.sleep(0.002)
    assert proc.wait() == 0, processes.output(proc)
    assert "Traceback" not in processes.output(proc)
    _, report = read_bag(out)
    assert report.ok and report.messages == {"/joint_states": COUNT, "/fault_truth": 1}


def test_help_needs_no_ros_graph():
    result = subprocess.run([executable("record"), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "SIGKILL" in result.stdout and "--chunk-seconds" in result.stdout


@pytest.mark.parametrize("args, message", [
    (["joint_states"], "topic names must be absolute"),
    (["--all", "/joint_states"], "give topics or --all"),
    (["--chunk-seconds", "0"], "--chunk-seconds must be > 0"),
    (["--drain-seconds", "-1"], "--drain-seconds must be finite and >= 0"),
    (["--drain-seconds", "nan"], "--drain-seconds must be finite and >= 0"),
    (["--drain-seconds", "inf"], "--drain-seconds must be finite and >= 0"),
    (["-o", "/nonexistent_dir/x.mcap"], "record: /nonexistent_dir/x.mcap: cannot create the bag"),
    (["-o", "{tmp}/x.mcap", "--ros-args", "-p"], "record: cannot start ROS: failed to initialize rcl"),
])
def test_bad_arguments_give_one_line_errors(args, message, ros_env, tmp_path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    result = subprocess.run([executable("record"), *args], capture_output=True, text=True, timeout=60, env=ros_env)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not list(tmp_path.iterdir())  # no bag left behind


def test_existing_output_is_not_replaced(tmp_path, ros_env):
    out = tmp_path / "keep.mcap"
    out.write_bytes(b"precious")
    result = subprocess.run([executable("record"), "-o", str(out)], capture_output=True, text=True, timeout=60,
                            env=ros_env)
    assert result.returncode == 2 and "exists" in result.stderr and out.read_bytes() == b"precious"


def test_a_stop_right_after_a_burst_writes_what_had_been_sent(publisher_node, processes, ros_env, tmp_path):
    """SIGINT the moment the last of a burst is published.

    The recorder drains what DDS holds for it before closing the bag. Without the drain it stopped on the
    next executor slice and the messages still queued for its callbacks were lost, with "wrote N messages"
    reporting fewer than were sent.
    """
    out = tmp_path / "burst.mcap"
    burst = 500   # within the recorder's history depth (1000): none may be dropped for lack of room
    proc = processes.start([executable("record"), "-o", str(out), "/joint_states", "--chunk-seconds", "0.2"],
                           ros_env, name="record")
    states = publisher_node.create_publisher(JointState, "/joint_states",
                                             QoSProfile(depth=burst, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_for(lambda: states.get_subscription_count(), STARTUP_S), processes.output(proc)
    assert wait_for(lambda: "subscribed to /joint_states" in processes.output(proc), STARTUP_S)
    for k in range(burst):
        states.publish(_state(k))
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0, processes.output(proc)
    assert f"wrote {burst} messages" in processes.output(proc), processes.output(proc)
    _, report = read_bag(out)
    assert report.ok and report.messages == {"/joint_states": burst}
