"""The monitor's robot model: from the shipped URDF, a file, URDF text or /robot_description; bad ones refused."""

import re
import subprocess
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from conftest import REPO, STARTUP_S, executable, wait_for
from model_fixtures import write_untrained_model

from fault_monitor.robot_model import RobotModelError, RobotParameters, build_robot_model
from fault_monitor.ros.monitor_node import MonitorNode
from sim_joint.robot import JOINT_NAMES

URDF = (REPO / "models" / "aubo_i3.urdf").read_text()


def test_the_shipped_urdf_reproduces_the_reference_gravity():
    robot = build_robot_model(None, JOINT_NAMES)
    g = robot.gravity([0.0, -0.26179, 1.74532, 0.436, 1.57, 0.0])
    assert g == pytest.approx([0, 8.47, -5.68, -0.42, 0, 0], abs=0.04)


def test_text_and_file_give_the_same_model(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(URDF)
    a, b = build_robot_model(URDF, JOINT_NAMES), build_robot_model(str(path), JOINT_NAMES)
    q = [0.1, -0.2, 1.5, 0.3, 1.2, 0.0]
    assert a.gravity(q) == pytest.approx(b.gravity(q))


@pytest.mark.parametrize("description, message", [
    ("<html><body>not a robot</body></html>", "not URDF"),
    ("<robot name='x'><link name='a'/><joint name='j' type='revolute'></robot>", "not valid XML"),
    ("<robot name='x'><link name='a'/><joint name='j' type='revolute'/></robot>", "not a valid URDF"),
    ("/nonexistent/arm.urdf", "neither URDF text nor a file"),
    (URDF.replace("wrist3_joint", "tool_joint"), "do not match the monitored joints"),
    (re.sub(r'<mass value="[^"]+"/>', '<mass value="-1.0"/>', URDF, count=2), "mass"),
    (re.sub(r'ixx="[^"]+"', 'ixx="nan"', URDF, count=3), "NaN"),
])
def test_bad_descriptions_are_refused_with_the_reason(description, message):
    with pytest.raises(RobotModelError, match=message):
        build_robot_model(description, JOINT_NAMES)


@pytest.mark.parametrize("parameters, message", [
    (RobotParameters(payload_kg=4.0), "outside the arm's rating"),
    (RobotParameters(payload_kg=float("nan")), "outside the arm's rating"),
    (RobotParameters(friction=(1.0, 2.0)), "friction needs 6 values"),
    (RobotParameters(armature=(0.1,) * 5 + (-0.1,)), "armature values must be finite and >= 0"),
])
def test_bad_parameters_are_refused(parameters, message):
    with pytest.raises(RobotModelError, match=message):
        build_robot_model(None, JOINT_NAMES, parameters)


def run_monitor(args, env):
    return subprocess.run([executable("monitor"), "--ros-args", *args], env=env, capture_output=True, text=True,
                          timeout=STARTUP_S)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    return write_untrained_model(tmp_path_factory.mktemp("model") / "m.pt")


@pytest.mark.parametrize("args, message", [
    (["-p", "payload_kg:=5.0"], "payload 5.0 kg outside the arm's rating"),
    (["-p", "robot_description:=<robot name='x'/>"], "not a valid URDF"),
    (["-p", "friction:=[1.0, 2.0]"], "friction needs 6 values"),
])
def test_the_node_refuses_to_start_naming_the_problem(ros_env, model_file, args, message):
    result = run_monitor(["-p", f"model_path:={model_file}", *args], ros_env)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr


def test_robot_parameters_are_refused_before_the_model_loads(ros_env, tmp_path):
    """What the parameters alone decide comes first: a wrong payload is named, not the missing model."""
    result = run_monitor(["-p", f"model_path:={tmp_path / 'absent.pt'}", "-p", "payload_kg:=5.0"], ros_env)
    assert result.returncode == 2 and "payload 5.0 kg outside the arm's rating" in result.stderr, result.stderr
    assert "absent.pt" not in result.stderr


def test_robot_description_topic_updates_the_model_and_a_bad_one_is_kept_out(rclpy_context, model_file):
    monitor = MonitorNode(context=rclpy_context, parameter_overrides=[Parameter("model_path", value=str(model_file))])
    node = Node("description_publisher", context=rclpy_context)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(String, "robot_description", qos)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(monitor)
    executor.add_node(node)
    try:
        observability = next(s for s in monitor.diagnostics_task.statuses(0) if s.name.endswith("observability"))
        values = {kv.key: kv.value for kv in observability.values}
        assert values["calibration"].startswith("none: the URDF's dynamics"), values    # no calibration given
        assert values["offset_rule_out"] == "off", values    # this fixture's fit does not restart at an onset
        before = monitor.pipeline.features.filter
        pub.publish(String(data="this is not a URDF"))
        end = time.monotonic() + 30
        while time.monotonic() < end and not monitor.diagnostics_task.robot_problem:
            executor.spin_once(timeout_sec=0.05)
        assert "not URDF" in monitor.diagnostics_task.robot_problem
        assert monitor.pipeline.features.filter is before        # the model in use is kept
        pub.publish(String(data=URDF))
        assert wait_for(lambda: (executor.spin_once(timeout_sec=0.05),
                                 monitor.pipeline.features.filter is not before)[1], 30)
        assert monitor.diagnostics_task.robot_problem == ""
    finally:
        monitor.destroy_node()
        node.destroy_node()
