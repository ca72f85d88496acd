"""The live sim_joint node: rate, stamps, run-time injection, /fault_truth, refusals."""

import subprocess
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from conftest import STARTUP_S, Spinner, executable

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fault_monitor.ros.fault_label import labels_by_joint, status_values

from fault_monitor.ros.stamps import parse_stamp, time_ns
from sim_joint.node import SimJointNode


class Recorder:
    def __init__(self, node):
        self.stamps = {"joint_states": [], "joint_commands": []}
        self.arrival = {"joint_states": [], "joint_commands": []}
        self.efforts = []
        self.truth = []
        self.sim_started = 0.0  # perf_counter() just before the simulation thread starts (set by the fixture)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic in self.stamps:
            node.create_subscription(JointState, topic, lambda m, t=topic: self._on_state(t, m), qos)
        node.create_subscription(DiagnosticArray, "fault_truth", self.truth.append,
                                 QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def _on_state(self, topic, msg):
        self.stamps[topic].append(time_ns(msg.header.stamp))
        self.arrival[topic].append(time.monotonic())
        if topic == "joint_states":
            self.efforts.append((time_ns(msg.header.stamp), list(msg.name), list(msg.effort)))


@pytest.fixture
def running_sim(rclpy_context):
    from rclpy.node import Node

    sim = SimJointNode(start=False, context=rclpy_context)
    listener = Node("listener", context=rclpy_context)
    recorder = Recorder(listener)
    recorder.sim_started = time.perf_counter()  # the wall clock the simulator paces against starts after this
    sim.start()
    spinner = Spinner(rclpy_context, sim, listener, timeout_s=0.05)
    yield sim, listener, recorder
    spinner.close()
    sim.stop()
    sim.destroy_node()
    listener.destroy_node()


def test_streams_1khz_with_stamps_exactly_1ms_apart_and_injects_by_parameter(running_sim):
    sim, listener, rec = running_sim
    # 2 s of sensor time on both streams, waited for by sensor time, not wall time. The
    # simulator and this Python listener (2000 messages/s) share one process: on a loaded
    # machine the listener lags past the publisher's 100-message history and loses samples,
    # and the simulator itself may fall behind (CI once delivered 30 messages/s). Rate is
    # bench/bench_sim.py's measure; this test checks the clock, the pacing and the warning.

    def covered(stamps):
        return (stamps[-1] - stamps[0]) / 1e9 if len(stamps) > 1 else 0.0

    deadline = time.monotonic() + 60
    while min(covered(v) for v in rec.stamps.values()) < 2.0 and time.monotonic() < deadline:
        time.sleep(0.05)
    for topic, stamps in rec.stamps.items():
        assert covered(stamps) >= 2.0, f"{topic}: {covered(stamps):.2f} s of sensor time in 60 s"
        # the 1 kHz sensor clock: stamps on the 1 ms grid from the stream's epoch, in order
        offsets = np.array(stamps) - sim.epoch_ns
        assert (offsets % 1_000_000 == 0).all(), f"{topic}: stamps off the 1 ms grid"
        steps = np.diff(offsets)
        assert (steps > 0).all(), f"{topic}: stamps out of order or repeated"
        # consecutive samples are exactly 1 ms apart (runs of delivered samples without a gap)
        longest = max(len(run) for run in np.split(steps, np.flatnonzero(steps != 1_000_000)))
        assert longest >= 20, f"{topic}: no 20 consecutive samples 1 ms apart (longest run {longest})"
        print(f"{topic}: {len(stamps)} of {covered(stamps) * 1000 + 1:.0f} samples delivered to the listener")
    # Paced by the wall clock: sensor time never runs ahead of it. Sensor time is read first:
    # read after the wall clock, a simulator catching up while this thread waits for the CPU
    # would look ahead of it (CI: 3.067 s of sensor time against 3.006 s read before).
    simulated = sim.sim.k / 1000.0
    wall = time.perf_counter() - rec.sim_started
    assert simulated <= wall + 0.002, f"{simulated:.3f} s of sensor time in {wall:.3f} s of wall time"
    # ... and when it falls more than RESYNC_AFTER_S behind, it says so instead of bursting.
    if wall - simulated > 2.0:
        assert sim.late_resyncs > 0, f"{wall - simulated:.1f} s behind the wall clock without a warning"

    # run-time injection through the parameter, validated
    result = sim.set_parameters([Parameter("fault.wrist1_joint", value="F7")])[0]
    assert result.successful, result.reason
    injected_at = time.monotonic()
    onset = None
    while time.monotonic() - injected_at < 30.0 and onset is None:   # generous: a loaded machine
        time.sleep(0.05)
        for m in rec.truth:
            label = labels_by_joint(m).get("wrist1_joint")
            if label is not None and label.code == "F7":
                wrist1 = next(st for st in m.status if st.name == "wrist1_joint")
                onset = parse_stamp(status_values(wrist1)["since"])
    assert onset is not None, "F7 on wrist1_joint never appeared on /fault_truth"
    # ... and in the stream: a limp actuator delivers no torque, so the measured effort
    # drops to noise. Selected by stamp: under load the listener may lag behind.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and sum(e[0] > onset + 50 * 1_000_000 for e in rec.efforts) < 50:
        time.sleep(0.05)
    after = [e[2][3] for e in rec.efforts if e[0] > onset + 50 * 1_000_000]
    assert len(after) >= 50, f"{len(after)} samples after the onset in 60 s"
    assert np.abs(after).max() < 0.2, "wrist1 effort should be noise only (rho = 0)"


def test_bad_runtime_parameters_are_rejected_with_a_reason(running_sim):
    sim, _, _ = running_sim
    bad_label = sim.set_parameters([Parameter("fault.wrist1_joint", value="F42")])[0]
    assert not bad_label.successful and "F42" in bad_label.reason
    bad_joint = sim.set_parameters([Parameter("fault.elbow_joint", value="F6")])[0]
    assert not bad_joint.successful and "unknown joint 'elbow_joint'" in bad_joint.reason
    bad_speed = sim.set_parameters([Parameter("speed", value=-1.0)])[0]
    assert not bad_speed.successful and "speed" in bad_speed.reason


def test_periodic_truth_reports_every_joint(running_sim):
    _, _, rec = running_sim
    deadline = time.monotonic() + 60   # truth_period is 1 s of sensor time: on a loaded machine, more wall time
    while len(rec.truth) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(rec.truth) >= 2
    assert [s.name for s in rec.truth[-1].status] == list(SimJointNode.__init__.__globals__["JOINT_NAMES"])


def test_a_failing_simulation_thread_stops_the_node_and_says_why(rclpy_context):
    """The stream's thread dying must not leave a node that answers but streams nothing."""
    sim = SimJointNode(start=False, context=rclpy_context)
    try:
        def diverged(*args):  # a fault injected into the real simulator
            raise FloatingPointError("integrator diverged")

        sim.sim.advance = diverged
        sim.start()
        deadline = time.monotonic() + 30
        while not sim.finished.is_set() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sim.finished.is_set() and sim.failure == "FloatingPointError: integrator diverged"
    finally:
        sim.stop()
        sim.destroy_node()


def test_use_sim_time_is_accepted(ros_env):
    result = run_sim(["--ros-args", "-p", "use_sim_time:=true", "-p", "duration:=0.2"], ros_env)
    assert result.returncode == 0 and "duration reached" in result.stderr, result.stderr


def run_sim(args, env, timeout=STARTUP_S):
    return subprocess.run([executable("sim_joint"), *args], env=env, capture_output=True, text=True, timeout=timeout)


def test_bad_schedule_is_refused_at_startup_naming_the_entry(tmp_path, ros_env):
    schedule = tmp_path / "bad.yaml"
    schedule.write_text("faults:\n  - {at: 1.0, joint: wrist1_joint, label: F6}\n"
                        "  - {at: 2.0, joint: wrist7_joint, label: F1}\n")
    result = run_sim(["--ros-args", "-p", f"schedule:={schedule}"], ros_env)
    assert result.returncode == 2
    assert "faults[1]" in result.stderr and "wrist7_joint" in result.stderr
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.parametrize("param,expected", [
    # non-finite, out of range, mistyped
    ("speed:=inf", "speed: inf refused: must be in [0.01, 100]"),
    ("speed:=2", "speed: must be of type double (default 1.0), got integer 2"),
    ("truth_period:=.nan", "truth_period: nan refused"),
    ("seed:=-1", "seed: -1 refused: must be in [0, 4294967295]"),
    ("amplitude:=[.nan,0.1,0.1,0.1,0.1,0.1]", "amplitude: needs finite values"),
    # what the arm cannot carry or follow, a wrong length, an unknown label
    ("payload_kg:=7.0", "payload_kg"),
    ("amplitude:=[0.1,0.2]", "amplitude"),
    ("fault.wrist1_joint:=F99", "F99"),
    ("frequency:=[3.0,3.0,3.0,3.0,3.0,3.0]", "velocity limit"),
])
def test_bad_parameters_are_refused_at_startup(ros_env, param, expected):
    result = run_sim(["--ros-args", "-p", param], ros_env)
    assert result.returncode == 2 and expected in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


def test_help_needs_no_ros_graph():
    result = subprocess.run([executable("sim_joint"), "--help"], capture_output=True, text=True, timeout=STARTUP_S)
    assert result.returncode == 0 and "fault.wrist1_joint" in result.stdout


def test_schedule_file_drives_faults_and_duration_ends_the_run(tmp_path, ros_env, processes):
    schedule = tmp_path / "s.yaml"
    schedule.write_text("faults:\n  - {at: 0.5, joint: foreArm_joint, label: F4}\n")
    proc = processes.start([executable("sim_joint"), "--ros-args", "-p", f"schedule:={schedule}", "-p",
                            "duration:=1.5", "-p", "speed:=2.0"], ros_env)
    assert proc.wait(timeout=STARTUP_S) == 0, processes.output(proc)
    assert "duration reached: 1500 samples" in processes.output(proc)
