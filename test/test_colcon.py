"""The package as colcon installs it (no symlinks): layout, every executable, every module, a live run.

Everything runs from the install space with the install's environment (install/setup.sh),
with the current directory outside the checkout and the venv's editable install out of
reach (test/isolated_python.py): shipped files come from share/fault_monitor, modules from
the install's site-packages, as after `ros2 run` on a robot.
"""

from __future__ import annotations

import re
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import REPO
from install_space import colcon_install, import_everything

EXECUTABLES = re.findall(r'^\s+"(\w+)": "[\w.]+:main",$', (REPO / "setup.py").read_text(), re.MULTILINE)


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    return colcon_install(tmp_path_factory)


@pytest.fixture
def install_env(install, ros_env, tmp_path):
    env = install.environment(dict(ros_env, HOME=str(tmp_path)))
    assert str(install.site_packages) in env["PYTHONPATH"].split(":")
    assert env["AMENT_PREFIX_PATH"].split(":")[0] == str(install.prefix)
    return env


def test_the_install_space_holds_every_executable_and_shipped_file(install):
    assert len(EXECUTABLES) >= 11 and "monitor" in EXECUTABLES and "sim_joint" in EXECUTABLES
    for name in EXECUTABLES:
        assert (install.lib / name).is_file(), f"{name} missing from lib/fault_monitor (ros2 run would not find it)"
    assert (install.share / "package.xml").is_file()
    for relative in ("models/aubo_i3.urdf", "models/dcnn.pt", "models/dcnn.json", "config/monitor.yaml",
                     "config/sim_joint.yaml", "dashboards/fault_monitor.json"):
        assert (install.share / relative).is_file(), f"share/fault_monitor/{relative} missing"
    assert sorted(p.name for p in (install.share / "bags" / "scenarios").glob("*.yaml")) == \
        sorted(p.name for p in (REPO / "bags" / "scenarios").glob("*.yaml"))
    assert (install.prefix / "share" / "ament_index" / "resource_index" / "packages" / "fault_monitor").is_file()
    static = REPO / "fault_monitor" / "dashboards" / "static"
    installed = install.site_packages / "fault_monitor" / "dashboards" / "static"
    assert sorted(p.name for p in installed.iterdir()) == sorted(p.name for p in static.iterdir())
    assert not list(install.site_packages.glob("fault_monitor*.egg-link")), "an egg-link: a symlink-style install"


def test_every_executable_answers_help_from_the_install_space(install, install_env, tmp_path):
    def run_help(name: str):
        return name, subprocess.run(install.command(name, "--help", env=install_env), env=install_env, cwd=tmp_path,
                                    capture_output=True, text=True, timeout=180)

    with ThreadPoolExecutor(max_workers=2) as pool:  # two cores: each help imports its modules (torch: ~2 s)
        results = dict(pool.map(run_help, EXECUTABLES))
    for name, result in results.items():
        assert result.returncode == 0, f"{name} --help: {result.stderr[-2000:]}"
        assert "usage" in result.stdout.lower(), f"{name} --help printed no usage:\n{result.stdout}"
        assert "Traceback" not in result.stderr
    assert "fault.wrist1_joint" in results["sim_joint"].stdout
    assert "confidence_threshold" in results["monitor"].stdout


def test_every_module_imports_from_the_installed_files(install, install_env, tmp_path):
    report = import_everything(install.site_packages, install_env, tmp_path)
    assert not report["failed"], "\n".join(f"{name}:\n{trace}" for name, trace in report["failed"].items())
    assert not report["outside"], report["outside"]
    assert not report["forbidden"], f"modules loaded from the checkout: {report['forbidden']}"
    assert "fault_monitor.classifiers.dcnn" in report["imported"] and "sim_joint.node" in report["imported"]
    assert str(REPO) not in report["sys_path"] and "" not in report["sys_path"]


def test_shipped_files_resolve_to_the_share_directory(install, install_env, tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from fault_monitor.resources import share_path\n"
                     "print(share_path('models/dcnn.pt')); print(share_path('models/aubo_i3.urdf'))\n")
    result = subprocess.run(install.python(str(probe), env=install_env), env=install_env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [str(install.share / "models" / "dcnn.pt"),
                                     str(install.share / "models" / "aubo_i3.urdf")]


def test_monitor_from_the_install_space_labels_sim_joint(install, install_env, tmp_path, processes,
                                                         rclpy_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from rclpy.qos import QoSProfile, ReliabilityPolicy

    def start(name: str, *args: str):
        log = tmp_path / f"{name}.log"
        handle = open(log, "wb")
        proc = subprocess.Popen(install.command(name, *args, env=install_env), env=install_env, cwd=tmp_path,
                                stdout=handle, stderr=subprocess.STDOUT)
        proc.log_path = log  # type: ignore[attr-defined]
        processes.procs.append((proc, log))
        return proc

    sim = start("sim_joint", "--ros-args", "-p", "duration:=120.0")
    monitor = start("monitor")
    node = Node("label_listener", context=rclpy_context)
    labels: list = []
    node.create_subscription(DiagnosticArray, "/fault_label", labels.append,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 90
        while not labels and time.monotonic() < deadline and sim.poll() is None and monitor.poll() is None:
            executor.spin_once(timeout_sec=0.1)
    finally:
        node.destroy_node()
    output = Path(monitor.log_path).read_text(errors="replace")  # type: ignore[attr-defined]
    assert labels, f"no /fault_label from the installed monitor:\n{output[-3000:]}"
    assert [s.name for s in labels[0].status] == ["shoulder_joint", "upperArm_joint", "foreArm_joint",
                                                  "wrist1_joint", "wrist2_joint", "wrist3_joint"]
    for proc in (monitor, sim):
        assert processes.stop(proc) == 0, Path(proc.log_path).read_text(errors="replace")[-3000:]
    assert "Traceback" not in output
