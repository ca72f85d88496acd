"""The monitor node over real DDS: the /fault_label contract, /diagnostics, STALE, bad input, refusals."""

import json
import subprocess
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from conftest import STARTUP_S, Spinner, executable, wait_for
from model_fixtures import write_untrained_model

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fault_monitor.ros.fault_label import FAULT_LABEL_KEYS, status_values

from fault_monitor.ros.stamps import level_int, time_ns, to_time
from fault_monitor.ros.monitor_node import MonitorNode
from fault_monitor.ros.run import StartupError
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

MS = 1_000_000
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    return write_untrained_model(tmp_path_factory.mktemp("model") / "m.pt")


class Harness:
    """A monitor and a test node (publisher + listener) in one process, spun in a thread."""

    def __init__(self, context, model_file, input_qos=QOS, matched=True, executor="single", **params):
        overrides = [Parameter("model_path", value=str(model_file))]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.monitor = MonitorNode(context=context, parameter_overrides=overrides)
        self.node = Node("tester", context=context)
        self.states = self.node.create_publisher(JointState, "joint_states", input_qos)
        self.commands = self.node.create_publisher(JointState, "joint_commands", input_qos)
        self.labels, self.diagnostics = [], []
        self.node.create_subscription(DiagnosticArray, "fault_label", self.labels.append, QOS)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self.diagnostics.append, QOS)
        self.spinner = Spinner(context, self.monitor, self.node, executor=executor)
        if matched:
            assert wait_for(lambda: self.states.get_subscription_count() and self.commands.get_subscription_count(),
                            30), "the monitor never subscribed /joint_states and /joint_commands"

    def close(self):
        self.spinner.close()
        self.monitor.destroy_node()
        self.node.destroy_node()

    def publish(self, stamp_ns, names, position, effort, reference, velocity=None, tau_cmd=None):
        msg = JointState(name=list(names), position=list(position), effort=list(effort),
                         velocity=list(velocity) if velocity is not None and len(velocity) == len(names) else [])
        msg.header.stamp = to_time(stamp_ns)
        self.states.publish(msg)
        if reference is not None:
            cmd = JointState(name=list(names), position=list(reference),
                             effort=list(tau_cmd) if tau_cmd is not None else list(effort))
            cmd.header.stamp = to_time(stamp_ns)
            self.commands.publish(cmd)

    def latest_diagnostics(self, task):
        for msg in reversed(self.diagnostics):
            for status in msg.status:
                if status.name == f"monitor: {task}":
                    return status
        return None


@pytest.fixture
def harness(rclpy_context, model_file):
    h = Harness(rclpy_context, model_file, stale_timeout=0.3)
    yield h
    h.close()


@pytest.fixture(scope="module")
def streams():
    return ArmSimulator(SimConfig(seed=8)).run(2000)


def publish_run(h, s, start_ns, rows, pace=0.0005, mutate=None):
    for k in rows:
        args = [start_ns + k * MS, JOINT_NAMES, s["q_sensor"][k], s["tau_meas"][k], s["q_ref"][k], s["v_sensor"][k]]
        if mutate:
            args = mutate(k, args)
            if args is None:
                continue
        h.publish(*args)
        time.sleep(pace)


def test_fault_label_contract_and_stale(harness, streams):
    start = 5_000 * 1_000 * MS
    publish_run(harness, streams, start, range(800))
    assert wait_for(lambda: any(level_int(m.status[0].level) in (0, 1, 2) and status_values(m.status[0])["raw_label"]
                                for m in harness.labels), 10)
    msg = [m for m in harness.labels if status_values(m.status[0])["raw_label"]][-1]
    assert [s.name for s in msg.status] == list(JOINT_NAMES)
    assert all(s.hardware_id == "aubo_i3" for s in msg.status)
    stamp = time_ns(msg.header.stamp)
    assert (stamp - start) % (50 * MS) == 0  # sensor time of the window's last sample, on a hop boundary
    for status in msg.status:
        values = status_values(status)
        assert tuple(values) == FAULT_LABEL_KEYS
        assert level_int(status.level) in (0, 1, 2)
        assert values["window_end"] == f"{stamp // 10**9}.{stamp % 10**9:09d}"
        probabilities = [float(values[f"p_F{i}"]) for i in range(1, 11)]
        assert sum(probabilities) == pytest.approx(1.0, abs=2e-3)
        assert float(values["latency_ms"]) >= 0
    # the stream stops: every joint goes STALE within the timeout
    n = len(harness.labels)
    assert wait_for(lambda: any(all(level_int(s.level) == 3 for s in m.status) for m in harness.labels[n:]), 30)


def test_diagnostics_follow_diagnostic_updater_conventions(harness, streams):
    publish_run(harness, streams, 7_000 * 1_000 * MS, range(1500))
    assert wait_for(lambda: harness.latest_diagnostics("inference") is not None, 30)
    time.sleep(1.1)
    names = {s.name for m in harness.diagnostics for s in m.status}
    for task in ("input joint_states", "input joint_commands", "buffers", "inference",
                 *(f"joint {j}" for j in JOINT_NAMES)):
        assert f"monitor: {task}" in names
    assert all(s.hardware_id == "aubo_i3" for m in harness.diagnostics for s in m.status)
    inference = status_values(harness.latest_diagnostics("inference"))
    assert inference["model_id"].startswith("dcnn-")
    assert inference["operating_point_alpha"] == "none"   # the untrained test model carries no class prior
    assert float(inference["latency_ms_p99"]) > 0


def test_every_bad_input_is_counted_and_the_node_keeps_going(harness, streams):
    start = 9_000 * 1_000 * MS

    def corrupt(k, args):
        stamp, names, pos, eff, ref, vel = args
        pos, eff = pos.copy(), eff.copy()
        if k == 300:
            pos[2] = np.nan                          # non-finite value
        elif k == 310:
            eff = eff[:4]                            # array length differs from name
        elif k == 320:
            stamp = 0                                # zero stamp
        elif k == 330:
            names = list(names[:5]) + ["gripper"]    # unknown and missing joint
        elif k == 340:
            stamp = start + 335 * MS                 # duplicate stamp
        elif 350 <= k < 360:
            return None                              # a gap of 10 samples
        return [stamp, names, pos, eff, ref, vel]

    publish_run(harness, streams, start, range(700), mutate=corrupt)

    def counted():   # /diagnostics comes at 1 Hz: wait for one that has seen the whole run
        d = harness.latest_diagnostics("input joint_states")
        return d is not None and int(status_values(d)["dropped_samples"]) >= 10

    assert wait_for(counted, 30), harness.latest_diagnostics("input joint_states")
    values = status_values(harness.latest_diagnostics("input joint_states"))
    assert int(values["rejected_non_finite"]) == 1
    assert int(values["rejected_length_mismatch"]) == 1
    assert int(values["rejected_zero_stamp"]) == 1
    assert int(values["unknown_joint_messages"]) >= 1 and int(values["missing_joint_messages"]) >= 1
    assert int(values["rejected_duplicate_stamp"]) == 1
    assert int(values["gaps"]) >= 1 and int(values["dropped_samples"]) >= 10
    # still alive and labelling after all of it
    n = len(harness.labels)
    publish_run(harness, streams, start, range(700, 1000))
    assert wait_for(lambda: len(harness.labels) > n, 30)


def test_time_going_backwards_resets_once_and_recovers(harness, streams):
    publish_run(harness, streams, 11_000 * 1_000 * MS, range(400))
    publish_run(harness, streams, 1_000 * 1_000 * MS, range(400, 800))  # a restarted simulator
    counters = harness.monitor.pipeline.streams["joint_states"].counters
    assert wait_for(lambda: counters.restarts == 1, 30)
    assert wait_for(lambda: harness.monitor.pipeline.buffer_fill()[0] > 0.35, 30)
    assert harness.monitor.pipeline.streams["joint_commands"].counters.restarts == 1


def test_without_joint_commands_the_sensor_side_alone_is_diagnosed(harness, streams):
    start = 13_000 * 1_000 * MS
    for k in range(600):
        harness.publish(start + k * MS, JOINT_NAMES, streams["q_sensor"][k], streams["tau_meas"][k], None,
                        streams["v_sensor"][k])
        time.sleep(0.0005)

    def sensor_only(msg):
        return all(status_values(s)["state"] in ("sensor_only", "low_confidence") for s in msg.status)

    assert wait_for(lambda: harness.labels and sensor_only(harness.labels[-1]), 30)
    for status in harness.labels[-1].status:
        if status_values(status)["state"] == "sensor_only" and status_values(status)["label"]:
            assert "actuator not assessed (no /joint_commands)" in status.message
            assert level_int(status.level) in (1, 2)  # WARN: sensor healthy; ERROR: a sensor fault


def test_an_eq12_model_without_joint_commands_makes_no_fault_claims(rclpy_context, tmp_path, streams):
    h = Harness(rclpy_context, write_untrained_model(tmp_path / "eq12.pt", kind="two_channel"), stale_timeout=0.3)
    try:
        start = 15_000 * 1_000 * MS
        for k in range(500):
            h.publish(start + k * MS, JOINT_NAMES, streams["q_sensor"][k], streams["tau_meas"][k], None)
            time.sleep(0.0005)
        assert wait_for(lambda: h.labels and h.labels[-1].status[0].message.startswith("no reference"), 30)
        assert all(level_int(s.level) == 1 and status_values(s)["label"] == "" for s in h.labels[-1].status)
    finally:
        h.close()


def test_parameters_are_validated_on_set(harness):
    monitor = harness.monitor
    assert not monitor.set_parameters([Parameter("hop_ms", value=0)])[0].successful
    assert not monitor.set_parameters([Parameter("confidence_threshold", value=1.5)])[0].successful
    assert monitor.set_parameters([Parameter("debounce", value=5)])[0].successful
    assert monitor.pipeline.config.debounce == 5
    result = monitor.set_parameters([Parameter("model_path", value="/tmp/x.pt")])[0]
    assert not result.successful  # read-only


BEST_EFFORT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


@pytest.mark.parametrize("executor", ["single", "events"])
def test_a_best_effort_publisher_is_received_best_effort(rclpy_context, model_file, streams, executor):
    # A driver publishing with SensorDataQoS: a reliable subscription never matches it, and the monitor
    # stayed STALE "no messages" (reproduced before input_reliability: the harness never matched). The
    # subscription is replaced from a timer: under the node's own EventsExecutor as well.
    h = Harness(rclpy_context, model_file, input_qos=BEST_EFFORT, executor=executor, stale_timeout=0.3)
    try:
        publish_run(h, streams, 21_000 * 1_000 * MS, range(800))
        assert wait_for(lambda: any(status_values(m.status[0])["raw_label"] for m in h.labels), 10), \
            "no classified window from a best-effort publisher"

        def adapted(task):
            status = h.latest_diagnostics(task)
            return status is not None and int(status_values(status)["messages"]) > 0

        assert wait_for(lambda: adapted("input joint_states") and adapted("input joint_commands"), 10)
        for stream in ("joint_states", "joint_commands"):
            values = status_values(h.latest_diagnostics(f"input {stream}"))
            assert values["reliability"].startswith("best effort (a publisher offers only best effort"), values
            assert values["incompatible_publishers"] == "0", values
    finally:
        h.close()


def test_input_reliability_reliable_names_the_publisher_it_cannot_receive(rclpy_context, model_file, streams):
    h = Harness(rclpy_context, model_file, input_qos=BEST_EFFORT, matched=False, input_reliability="reliable",
                stale_timeout=0.3)
    try:
        def refused():
            status = h.latest_diagnostics("input joint_states")
            return status is not None and "offer only best effort" in status.message

        publish_run(h, streams, 23_000 * 1_000 * MS, range(200))
        assert wait_for(refused, 10), [s.message for m in h.diagnostics[-1:] for s in m.status]
        status = h.latest_diagnostics("input joint_states")
        values = status_values(status)
        assert level_int(status.level) == 3 and values["messages"] == "0" and values["reliability"] == "reliable"
        assert status.message == ("no messages (1 publisher(s) offer only best effort, which a reliable "
                                  "subscription cannot receive (input_reliability 'auto' would subscribe best "
                                  "effort))")
        assert values["incompatible_publishers"] == "1"
    finally:
        h.close()


def test_a_matched_publisher_that_delivers_nothing_is_subscribed_again(rclpy_context, model_file, streams):
    """A reader DDS matched but leaves unfed (Fast DDS after a SIGKILLed predecessor): a new one is made."""
    h = Harness(rclpy_context, model_file, executor="events", input_stall_timeout=0.5, stale_timeout=0.3)
    try:
        first = h.monitor.input_subscriptions["joint_states"]
        stall = h.monitor.stalls["joint_states"]
        assert wait_for(lambda: stall.resubscriptions >= 1, 30), "a matched, silent publisher was never re-subscribed"
        assert h.monitor.input_subscriptions["joint_states"] is not first

        def named():
            status = h.latest_diagnostics("input joint_states")
            return status is not None and \
                "1 publisher(s) matched, nothing delivered; subscribed again" in status.message

        assert wait_for(named, 10), [s.message for m in h.diagnostics[-1:] for s in m.status]
        values = status_values(h.latest_diagnostics("input joint_states"))
        assert values["matched_publishers"] == "1" and int(values["resubscribed_unfed"]) >= 1, values
        assert wait_for(lambda: h.states.get_subscription_count() == 1, 30)    # the new reader is matched
        publish_run(h, streams, 25_000 * 1_000 * MS, range(800))
        assert wait_for(lambda: any(status_values(m.status[0])["raw_label"] for m in h.labels), 10), \
            "no classified window after the new subscription"
        assert stall.wait_ns == stall.after_ns      # delivery works: the wait is back to its start
    finally:
        h.close()


def test_an_unknown_input_reliability_is_refused_at_startup(rclpy_context, model_file):
    with pytest.raises(StartupError, match="input_reliability.*must be one of auto, reliable, best_effort"):
        MonitorNode(context=rclpy_context, parameter_overrides=[Parameter("model_path", value=str(model_file)),
                                                                Parameter("input_reliability", value="sometimes")])


def run_monitor(args, env):
    return subprocess.run([executable("monitor"), "--ros-args", *args], env=env, capture_output=True, text=True,
                          timeout=60)


def test_refuses_to_start_without_a_usable_model(tmp_path, ros_env, model_file):
    missing = run_monitor(["-p", f"model_path:={tmp_path}/none.pt"], ros_env)
    assert missing.returncode == 2 and "none.pt: model file not found" in missing.stderr
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(model_file.read_bytes()[:1000])
    (tmp_path / "corrupt.json").write_text(model_file.with_suffix(".json").read_text())
    bad = run_monitor(["-p", f"model_path:={corrupt}"], ros_env)
    assert bad.returncode == 2 and "corrupt.pt: contents do not match corrupt.json (SHA-256 differs)" in bad.stderr
    mismatched = tmp_path / "mismatch.pt"
    mismatched.write_bytes(model_file.read_bytes())
    meta = model_file.with_suffix(".json").read_text().replace('"F10 healthy"', '"F10 fine"')
    (tmp_path / "mismatch.json").write_text(meta)
    other = run_monitor(["-p", f"model_path:={mismatched}"], ros_env)
    assert other.returncode == 2 and "another label set" in other.stderr
    for result in (missing, bad, other):
        assert "Traceback" not in result.stderr


def test_bad_parameter_at_startup_is_refused(ros_env, model_file):
    result = run_monitor(["-p", f"model_path:={model_file}", "-p", "hop_ms:=0"], ros_env)
    assert result.returncode == 2 and "hop_ms" in result.stderr and "Traceback" not in result.stderr


def test_help():
    result = subprocess.run([executable("monitor"), "--help"], capture_output=True, text=True, timeout=STARTUP_S)
    assert result.returncode == 0 and "confidence_threshold" in result.stdout


def test_operating_point_alpha_moves_the_models_operating_point(rclpy_context, tmp_path):
    path = write_untrained_model(tmp_path / "m.pt")
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["operating_point"] = {"class_prior": [0.02] * 9 + [0.82], "alpha": 0.75}
    path.with_suffix(".json").write_text(json.dumps(meta))
    model_alpha = Harness(rclpy_context, path)
    raw = Harness(rclpy_context, path, operating_point_alpha=0.0)
    try:
        assert model_alpha.monitor.pipeline.model.meta["operating_point"]["alpha"] == 0.75
        assert raw.monitor.pipeline.model.meta["operating_point"]["alpha"] == 0.0
        assert not raw.monitor.pipeline.model.log_prior.any()
        for harness, alpha in ((model_alpha, "0.75"), (raw, "0")):   # /diagnostics says which one labels
            inference = next(s for s in harness.monitor.diagnostics_task.statuses(0) if s.name.endswith("inference"))
            assert status_values(inference)["operating_point_alpha"] == alpha
    finally:
        model_alpha.close()
        raw.close()


def test_a_class_wise_operating_point_is_reported_and_a_parameter_replaces_it(rclpy_context, tmp_path):
    path = write_untrained_model(tmp_path / "m.pt")
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["operating_point"] = {"class_prior": [0.02] * 9 + [0.82], "alpha": 0.75,
                               "class_alpha": [0.75, 0.25] + [0.75] * 8}
    path.with_suffix(".json").write_text(json.dumps(meta))
    own = Harness(rclpy_context, path)
    uniform = Harness(rclpy_context, path, operating_point_alpha=0.5)
    try:
        for harness, said in ((own, "0.75 (F2 0.25)"), (uniform, "0.5")):
            inference = next(s for s in harness.monitor.diagnostics_task.statuses(0) if s.name.endswith("inference"))
            assert status_values(inference)["operating_point_alpha"] == said
        assert "class_alpha" not in uniform.monitor.pipeline.model.meta["operating_point"]
    finally:
        own.close()
        uniform.close()


def test_operating_point_alpha_on_a_model_without_one_is_refused_at_startup(ros_env, model_file):
    result = run_monitor(["-p", f"model_path:={model_file}", "-p", "operating_point_alpha:=0.5"], ros_env)
    assert result.returncode == 2 and "operating_point_alpha 0.5: " in result.stderr, result.stderr
    assert "no operating_point" in result.stderr and "Traceback" not in result.stderr
    above = run_monitor(["-p", f"model_path:={model_file}", "-p", "operating_point_alpha:=9.0"], ros_env)
    assert above.returncode == 2 and "operating_point_alpha" in above.stderr and "Traceback" not in above.stderr
