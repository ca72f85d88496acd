"""What a ROS user expects of the nodes, each checked the way the ROS tools see it.

- parameters through the parameter services (`ros2 param describe/set/get` call the same
  DescribeParameters, SetParameters, GetParameters services from another node): descriptions,
  ranges, read-only flags, refusals with reasons, use_sim_time accepted;
- --ros-args --params-file and -r remapping for every node, from the colcon install space;
- /fault_label and /diagnostics as rqt_robot_monitor and diagnostic_aggregator read them, and
  /fault_label's documented QoS serving a late joiner its recent history.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from conftest import STARTUP_S, Spinner, executable, wait_for
from install_space import colcon_install
from model_fixtures import write_untrained_model

from fault_monitor.ros.qos import FAULT_LABEL_QOS, LABEL_HISTORY
from fault_monitor.ros.stamps import level_int, time_ns
from sim_joint.interface import PARAMETERS as SIM_PARAMETERS
from sim_joint.robot import JOINT_NAMES

VOLATILE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


class RosTools:
    """A node of its own, spun in a thread.

    It calls other nodes' parameter services and reads the graph as the ros2 command-line tools do;
    nodes given to it are spun by the same executor.
    """

    def __init__(self, context, *nodes: Node) -> None:
        self.node = Node("ros2cli_like", context=context)
        self.spinner = Spinner(context, self.node, *nodes)

    def close(self) -> None:
        self.spinner.close()
        self.node.destroy_node()

    def call(self, srv_type, service: str, request, timeout: float = 30.0):
        client = self.node.create_client(srv_type, service)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f"{service} is not offered"
            future = client.call_async(request)
            assert wait_for(future.done, timeout), f"{service} did not answer"
            return future.result()
        finally:
            self.node.destroy_client(client)

    def describe(self, node: str, names: list[str]) -> dict:
        result = self.call(DescribeParameters, f"{node}/describe_parameters", DescribeParameters.Request(names=names))
        return {d.name: d for d in result.descriptors}

    def set(self, node: str, name: str, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.call(SetParameters, f"{node}/set_parameters", request).results[0]

    def get(self, node: str, names: list[str]) -> dict:
        result = self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names))
        return {name: parameter_value_to_python(value) for name, value in zip(names, result.values)}

    def publishers(self, topic: str) -> list:
        return self.node.get_publishers_info_by_topic(topic)

    def subscribers(self, topic: str) -> list:
        return self.node.get_subscriptions_info_by_topic(topic)


@pytest.fixture
def sim_node(rclpy_context):
    from sim_joint.node import SimJointNode

    sim = SimJointNode(context=rclpy_context)
    tools = RosTools(rclpy_context, sim)
    yield sim, tools
    tools.close()
    sim.stop()
    sim.destroy_node()


@pytest.fixture
def monitor_node(rclpy_context, tmp_path):
    from fault_monitor.ros.monitor_node import MonitorNode

    model = write_untrained_model(tmp_path / "m.pt")
    monitor = MonitorNode(context=rclpy_context, parameter_overrides=[Parameter("model_path", value=str(model))])
    tools = RosTools(rclpy_context, monitor)
    yield monitor, tools
    tools.close()
    monitor.destroy_node()


def check_described(tools: RosTools, node: str, specs) -> dict:
    """Every declared parameter carries its table's description, read-only flag and rule; the descriptors."""
    descriptors = tools.describe(node, [s.name for s in specs])
    for spec in specs:
        described = descriptors[spec.name]
        assert described.description == spec.description, spec.name
        assert described.read_only == spec.read_only, spec.name
        assert described.additional_constraints == spec.constraints, spec.name
    return descriptors


def bounds(descriptor) -> tuple:
    """(from_value, to_value) of the one range of a parameter's type: integer_range or floating_point_range."""
    integer = descriptor.type == ParameterType.PARAMETER_INTEGER
    [allowed] = descriptor.integer_range if integer else descriptor.floating_point_range
    return allowed.from_value, allowed.to_value


def test_sim_joint_describes_its_parameters_with_ranges(sim_node):
    _, tools = sim_node
    described = check_described(tools, "/sim_joint", SIM_PARAMETERS)
    assert bounds(described["speed"]) == (0.01, 100.0)
    assert bounds(described["seed"]) == (0, 2**32 - 1) and described["seed"].read_only
    assert bounds(described["duration"]) == (0.0, sys.float_info.max)  # any finite value
    assert described["robot_name"].read_only


def test_sim_joint_refuses_values_that_would_break_it_and_keeps_streaming(sim_node):
    sim, tools = sim_node
    for value in (math.inf, math.nan, 0.0, -1.0, 1e9):
        result = tools.set("/sim_joint", "speed", value)
        assert not result.successful and "speed" in result.reason, (value, result.reason)
    assert not tools.set("/sim_joint", "duration", math.inf).successful
    assert not tools.set("/sim_joint", "truth_period", math.inf).successful
    refused = tools.set("/sim_joint", "robot_name", "other_arm")
    assert not refused.successful and "read-only" in refused.reason
    assert not tools.set("/sim_joint", "speed", 2).successful  # an integer for a double: ROS's type rule
    k = sim.sim.k
    assert wait_for(lambda: sim.sim.k > k + 100, 10), "the simulation thread stopped"
    assert not sim.finished.is_set() and sim.failure is None


def test_sim_joint_applies_what_it_accepts_at_run_time(sim_node):
    sim, tools = sim_node
    assert tools.set("/sim_joint", "use_sim_time", True).successful
    assert tools.get("/sim_joint", ["use_sim_time"]) == {"use_sim_time": True}
    assert tools.set("/sim_joint", "truth_period", 0.25).successful and sim.truth.period == 250
    assert tools.set("/sim_joint", "speed", 2.0).successful and sim.speed == 2.0
    assert wait_for(lambda: sim.sim.k > 300, 10)
    assert tools.set("/sim_joint", "duration", 0.3).successful  # below the time simulated: stops at once
    assert wait_for(sim.finished.is_set, 5) and sim.failure is None


def test_monitor_describes_and_guards_its_parameters(monitor_node):
    from fault_monitor.ros.monitor_node import PARAMETERS

    monitor, tools = monitor_node
    described = check_described(tools, "/monitor", PARAMETERS)
    assert bounds(described["hop_ms"]) == (1, 1000)
    assert bounds(described["stale_timeout"]) == (0.01, 3600.0)
    for name, value in (("stale_timeout", math.inf), ("stale_timeout", math.nan), ("stale_timeout", 0.0),
                        ("confidence_threshold", 1.5), ("hop_ms", 0), ("debounce", 1000)):
        result = tools.set("/monitor", name, value)
        assert not result.successful, (name, value)
    for name in ("robot_name", "model_path", "diagnostics_period"):
        assert described[name].read_only
        assert not tools.set("/monitor", name, tools.get("/monitor", [name])[name]).successful
    assert tools.set("/monitor", "use_sim_time", True).successful
    assert tools.set("/monitor", "stale_timeout", 2.0).successful
    assert monitor.pipeline.config.stale_timeout_s == 2.0


@pytest.mark.parametrize("param, expected", [
    ("stale_timeout:=inf", "parameter stale_timeout: inf refused: must be in [0.01, 3600]"),
    ("hop_ms:=50.0", "parameter hop_ms: must be of type integer (default 50), got double 50.0"),
])
def test_monitor_refuses_such_values_at_startup(ros_env, param, expected):
    result = subprocess.run([executable("monitor"), "--ros-args", "-p", param], env=ros_env, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and expected in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


# -- from the install space: --params-file and -r for every node ------------------------------------
NODE_RUNS = {
    # executable: (new node name, parameters in the file, remapped topic, extra arguments)
    "sim_joint": ("arm_sim", {"speed": 0.5, "truth_period": 0.5, "duration": 120.0}, "/sim_b/joint_states",
                  ["-r", "joint_states:=/sim_b/joint_states"]),
    "monitor": ("monitor_b", {"hop_ms": 100, "robot_name": "arm_b"}, "/robot_b/fault_label",
                ["-r", "fault_label:=/robot_b/fault_label", "-r", "joint_states:=/robot_b/joint_states"]),
    "record": ("record_b", {"use_sim_time": False}, "/sim_b/joint_states", []),
    "dashboard_bridge": ("bridge_b", {"port": 0, "discovery_period": 0.25}, "/viewers_b/diagnostics",
                         ["-r", "diagnostics:=/viewers_b/diagnostics"]),
    "dashboard": ("page_b", {"port": 0, "history": 50}, "/viewers_c/diagnostics",
                  ["-r", "diagnostics:=/viewers_c/diagnostics"]),
}


@pytest.fixture(scope="module")
def installed_nodes(tmp_path_factory):
    """Every node started from the colcon install space with a parameter file and remappings."""
    from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id

    install = colcon_install(tmp_path_factory)
    work = tmp_path_factory.mktemp("conventions")
    domain = claim_domain_id()
    env = install.environment(dict(localhost_env(domain), HOME=str(work)))
    procs = {}
    try:
        for name, (node, params, _, remaps) in NODE_RUNS.items():
            params_file = work / f"{name}.yaml"
            params_file.write_text(yaml.safe_dump({node: {"ros__parameters": params}}))
            args = ["-o", str(work / "b.mcap"), "/sim_b/joint_states"] if name == "record" else []
            command = install.command(name, *args, "--ros-args", "--params-file", str(params_file),
                                      "-r", f"__node:={node}", *remaps, env=env)
            log = open(work / f"{name}.log", "wb")
            procs[name] = (subprocess.Popen(command, env=env, cwd=work, stdout=log, stderr=subprocess.STDOUT),
                           work / f"{name}.log")
        yield domain, procs
    finally:
        for proc, _ in procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc, _ in procs.values():
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        release_domain_id(domain)


@pytest.mark.parametrize("name", list(NODE_RUNS))
def test_params_file_and_remapping_from_the_install_space(installed_nodes, name):
    import rclpy
    from rclpy.context import Context

    domain, procs = installed_nodes
    node, params, topic, _ = NODE_RUNS[name]
    proc, log = procs[name]
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    tools = RosTools(context)
    try:
        names = lambda: [n for n, _ in tools.node.get_node_names_and_namespaces()]  # noqa: E731
        assert wait_for(lambda: node in names() or proc.poll() is not None, STARTUP_S), names()
        assert proc.poll() is None, Path(log).read_text(errors="replace")[-3000:]
        assert tools.get(f"/{node}", list(params)) == params
        if topic is not None:
            endpoints = lambda: tools.publishers(topic) + tools.subscribers(topic)  # noqa: E731
            assert wait_for(lambda: any(e.node_name == node for e in endpoints()), STARTUP_S), \
                f"{node} has nothing on {topic}: {tools.node.get_topic_names_and_types()}"
        assert tools.set(f"/{node}", "use_sim_time", False).successful
    finally:
        tools.close()
        rclpy.try_shutdown(context=context)


# -- /fault_label and /diagnostics as the diagnostics tools read them ---------------------------------
def check_diagnostic_arrays(messages: list, robot: str) -> set[str]:
    """rqt_robot_monitor / diagnostic_aggregator's expectations; returns the status names."""
    assert messages
    names_per_message = []
    for msg in messages:
        # the /fault_label contract (ros/fault_label.py): STALE before the first sample carries stamp 0
        before_any_sample = all(level_int(s.level) == 3 for s in msg.status) and msg.status
        assert time_ns(msg.header.stamp) > 0 or before_any_sample, msg
        names = [s.name for s in msg.status]
        assert len(names) == len(set(names)) and all(names), names
        names_per_message.append(tuple(names))
        for status in msg.status:
            assert status.hardware_id == robot, status.name
            assert level_int(status.level) in (0, 1, 2, 3), status.level
            assert all(isinstance(v.key, str) and v.key and isinstance(v.value, str) for v in status.values)
    return {name for names in names_per_message for name in names}


def test_fault_label_and_diagnostics_for_rqt_and_late_joiners(rclpy_context, ros_env, processes):
    processes.start([executable("sim_joint"), "--ros-args", "-p", "duration:=120.0"], ros_env)
    monitor = processes.start([executable("monitor")], ros_env)
    node = Node("diagnostics_reader", context=rclpy_context)
    labels: list = []
    diagnostics: list = []
    node.create_subscription(DiagnosticArray, "/fault_label", labels.append, VOLATILE)
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, VOLATILE)
    tools = RosTools(rclpy_context, node)
    try:
        assert wait_for(lambda: len(labels) >= 40 and len(diagnostics) >= 3 or monitor.poll() is not None, 120), \
            processes.output(monitor)[-3000:]
        offer = tools.publishers("/fault_label")[0].qos_profile
        assert offer.reliability == ReliabilityPolicy.RELIABLE
        assert offer.durability == DurabilityPolicy.TRANSIENT_LOCAL, "/fault_label does not keep a history"
        # a dashboard joining now, with the documented QoS, gets the recent labels at once
        # History, not live: a message the live reader had already had when this one received it. (Not
        # "older than the join": matching may take seconds on a loaded machine, and the history moves on.)
        late: list = []
        history: list = []

        def on_late(m):
            late.append(m)
            history.append(time_ns(m.header.stamp) <= time_ns(labels[-1].header.stamp))

        node.create_subscription(DiagnosticArray, "/fault_label", on_late, FAULT_LABEL_QOS)
        assert wait_for(lambda: sum(history) >= min(40, LABEL_HISTORY), 60), f"{sum(history)} of {len(late)}"
        stamps = [time_ns(m.header.stamp) for m in late]
        assert stamps == sorted(stamps)
        # One message per hop; STALE ones (before the first sample, or during a silence) carry the newest
        # sensor time seen, so only the classified hops' stamps are unique.
        hops = [time_ns(m.header.stamp) for m in late if not all(level_int(s.level) == 3 for s in m.status)]
        assert hops and len(set(hops)) == len(hops)
    finally:
        tools.close()
        node.destroy_node()
    label_names = check_diagnostic_arrays(labels, "aubo_i3")
    assert all([s.name for s in m.status] == list(JOINT_NAMES) for m in labels)
    assert label_names == set(JOINT_NAMES)
    names = check_diagnostic_arrays(diagnostics, "aubo_i3")
    assert all(name.startswith("monitor: ") for name in names)  # diagnostic_updater's "<node>: <task>"
    assert names == {s.name for s in diagnostics[-1].status}  # stable: no name ever changes or disappears
