"""Faults of the processes themselves, with real processes over real DDS: sim_joint and monitor.

- kill -9 of the monitor mid-run, then a restart: labels resume within one window plus the
  debounce of the new monitor's first sample;
- kill -9 of the simulator: every joint STALE within stale_timeout, and never a fault label;
- SIGSTOP of the simulator for 5 s, then SIGCONT: STALE while it is stopped (the gap,
  reported), no false fault after it resumes, and the gap counted on /diagnostics.
The labels are the shipped model's (an untrained one when none is shipped): each assertion is
about what the kill or the pause changes, never about the model's accuracy on the healthy arm.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass

import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from conftest import STARTUP_S, Spinner, executable, wait_for
from model_fixtures import monitor_model

from diagnostic_msgs.msg import DiagnosticArray

from fault_monitor.model_io import load_model
from fault_monitor.residuals import WARM_UP_SAMPLES
from fault_monitor.ros.fault_label import status_values
from fault_monitor.ros.stamps import level_int, time_ns

HOP_MS = 50
DEBOUNCE = 3
STALE_TIMEOUT_S = 0.5
STALE = 3
ERROR = 2


@dataclass
class Label:
    received: float                  # time.monotonic() in this process
    stamp_ns: int
    levels: dict[str, int]
    labels: dict[str, str]           # the debounced label per joint ("" before the first)
    states: dict[str, str]

    @property
    def stale(self) -> bool:
        return all(level == STALE for level in self.levels.values())

    @property
    def labelled(self) -> bool:
        return not self.stale and all(self.labels.values())


class Watch:
    """/fault_label and /diagnostics as the test process receives them, spun in a thread."""

    def __init__(self, context) -> None:
        self.node = Node("process_fault_watch", context=context)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.labels: list[Label] = []
        self.diagnostics: list[tuple[float, dict[str, dict[str, str]]]] = []
        self.node.create_subscription(DiagnosticArray, "fault_label", self._on_label, qos)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics, qos)
        self.spinner = Spinner(context, self.node)

    def _on_label(self, msg) -> None:
        values = {s.name: status_values(s) for s in msg.status}
        self.labels.append(Label(time.monotonic(), time_ns(msg.header.stamp),
                                 {s.name: level_int(s.level) for s in msg.status},
                                 {j: v["label"] for j, v in values.items()},
                                 {j: v["state"] for j, v in values.items()}))

    def _on_diagnostics(self, msg) -> None:
        statuses = {s.name: status_values(s) | {"_message": s.message} for s in msg.status}
        self.diagnostics.append((time.monotonic(), statuses))

    def after(self, t: float) -> list[Label]:
        return [m for m in list(self.labels) if m.received > t]

    def close(self) -> None:
        self.spinner.close()
        self.node.destroy_node()


@pytest.fixture
def watch(rclpy_context):
    w = Watch(rclpy_context)
    yield w
    w.close()


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> str:
    return monitor_model(tmp_path_factory.mktemp("model"))


def start_monitor(processes, env, model_path: str):
    return processes.start([executable("monitor"), "--ros-args", "-p", f"model_path:={model_path}", "-p",
                            f"hop_ms:={HOP_MS}", "-p", f"debounce:={DEBOUNCE}", "-p",
                            f"stale_timeout:={STALE_TIMEOUT_S}"], env, "monitor")


def start_sim(processes, env):
    return processes.start([executable("sim_joint")], env, "sim_joint")


def wait_for_labels(watch: Watch, after: float, procs, timeout: float = STARTUP_S) -> Label:
    """Wait for the first message after `after` with a debounced label on every joint.

    (Generous: start-up on a busy machine.)
    """
    def found():
        return next((m for m in watch.after(after) if m.labelled), None)

    ok = wait_for(lambda: found() is not None or any(p.poll() is not None for p in procs), timeout, 0.1)
    for p in procs:
        assert p.poll() is None, f"{p.args[0]} exited with {p.returncode}"
    latest = watch.after(after)[-1:]
    # what the monitor said about its streams: tells "no data reached it" from "data, no label"
    streams = [{name: values for name, values in d.items() if ": input " in name}
               for t, d in watch.diagnostics if t > after][-1:]
    assert ok and found() is not None, (
        f"no labelled /fault_label within the wait; {len(watch.after(after))} messages, the latest: "
        f"{[(m.labels, m.states) for m in latest]}; the latest /diagnostics of its streams: {streams}")
    return found()


def start_and_settle(processes, env, watch: Watch, model_path: str):
    """Start the monitor and the simulator, wait for a label on every joint, then 1 s more.

    Returns (monitor, sim, the labels of the latest message that is not STALE).
    """
    monitor = start_monitor(processes, env, model_path)
    sim = start_sim(processes, env)
    labelled = wait_for_labels(watch, 0.0, [monitor, sim])
    time.sleep(1.0)
    return monitor, sim, [m for m in watch.after(labelled.received) if not m.stale][-1].labels


def test_monitor_killed_and_restarted_resumes_labelling_within_one_window_and_the_debounce(
        processes, ros_env, watch, model_path):
    model = load_model(model_path)
    # UDP only, no shared memory: Fast DDS 2.14's shared-memory transport can leave a restarted reader
    # matched but fed nothing after its predecessor was SIGKILLed (eProsima/Fast-DDS#5469, #5053); seen
    # once in a full run here as a second monitor with no /joint_states for 60 s. Both issues are open upstream.
    ros_env = dict(ros_env, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    first_monitor = start_monitor(processes, ros_env, model_path)
    sim = start_sim(processes, ros_env)
    wait_for_labels(watch, 0.0, [first_monitor, sim])
    first_monitor.send_signal(signal.SIGKILL)
    first_monitor.wait(timeout=10)
    killed = time.monotonic()
    time.sleep(1.0)
    assert sim.poll() is None
    second_monitor = start_monitor(processes, ros_env, model_path)
    labelled = wait_for_labels(watch, killed, [second_monitor, sim])
    # The new monitor's first hop with data (both streams: an Eq. 12 model says no_reference until the
    # commands come) lies less than a hop after its first sample: measured from it, the check is lenient
    # by less than a hop.
    first_hop = next(m for m in watch.after(killed) if not m.stale and set(m.states.values()) != {"no_reference"})
    # One window (the residual input's is complete only once the front end has warmed up) + the debounce.
    window = model.window + (WARM_UP_SAMPLES if model.spec.kind == "residual" else 0)
    bound_ns = (window + DEBOUNCE * HOP_MS) * 1_000_000
    assert labelled.stamp_ns - first_hop.stamp_ns <= bound_ns, (
        f"labels resumed {(labelled.stamp_ns - first_hop.stamp_ns) / 1e6:.0f} ms of sensor time after the new "
        f"monitor's first hop with data; contract {bound_ns / 1e6:.0f} ms")
    assert sim.poll() is None and second_monitor.poll() is None
    assert "Traceback" not in processes.output(second_monitor)


def test_killed_simulator_makes_every_joint_stale_within_the_timeout_and_never_a_fault(
        processes, ros_env, watch, model_path):
    monitor, sim, last_labels = start_and_settle(processes, ros_env, watch, model_path)
    killed = time.monotonic()   # read before the kill: read after, a descheduled test thread reads it late
    sim.send_signal(signal.SIGKILL)
    assert wait_for(lambda: any(m.stale for m in watch.after(killed)), 30)
    time.sleep(1.0)
    after = watch.after(killed)
    # The STALE that the kill caused begins the final run of STALE messages. A starved simulator may
    # have paused past stale_timeout just before (its "behind the wall clock" warning): a STALE, then
    # labels again. How soon after the kill it comes is a matter of the machine's load (0.74 s seen on
    # a loaded one): the exact timeout is tested on the pipeline's own clock (test_pipeline).
    first = next((i for i in range(len(after)) if all(m.stale for m in after[i:])), None)
    assert first is not None, f"not STALE at the end, 1 s after the first STALE: {after[-1]}"
    stale = after[first]
    assert stale.received - killed >= STALE_TIMEOUT_S - HOP_MS / 1000, (
        f"STALE {stale.received - killed:.3f} s after the kill, before stale_timeout {STALE_TIMEOUT_S} s")
    assert monitor.poll() is None
    for m in after:   # the kill changes no label ...
        for joint, label in m.labels.items():
            assert label == last_labels[joint], f"{joint}: label {last_labels[joint]} became {label} after the kill"
    for m in after[first:]:   # ... and from STALE on, nothing claims a fault
        assert ERROR not in m.levels.values(), f"a fault claimed after the simulator died: {m}"


def test_paused_simulator_reports_the_gap_and_resumes_without_a_false_fault(processes, ros_env, watch, model_path):
    monitor, sim, before = start_and_settle(processes, ros_env, watch, model_path)
    stopped = time.monotonic()   # read before the signal: a descheduled test thread reads it late
    sim.send_signal(signal.SIGSTOP)
    time.sleep(5.0)
    sim.send_signal(signal.SIGCONT)
    resumed = time.monotonic()
    during = [m for m in watch.labels if stopped < m.received <= resumed]
    assert any(m.stale for m in during), "no STALE while the simulator was stopped"
    wait_for_labels(watch, resumed, [monitor, sim])
    time.sleep(3.0)
    for m in watch.after(resumed):
        for joint, label in m.labels.items():
            if label and label != "F10":
                assert label == before[joint], f"{joint}: false fault {label} after the pause (was {before[joint]})"
    assert wait_for(lambda: watch.diagnostics and watch.diagnostics[-1][0] > resumed + 1.0, 30)
    states = watch.diagnostics[-1][1]["monitor: input joint_states"]
    assert int(states["stalls"]) >= 1, f"the 5 s pause is not counted on /diagnostics: {states}"
    # at least 5 s stopped; the monitor's arrival clock sees less by whatever backlog it had (loaded: ~1 s)
    assert float(states["longest_stall_s"]) >= 3.0, states
    assert sim.poll() is None and monitor.poll() is None
