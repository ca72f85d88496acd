"""Shared fixtures: a private ROS domain per test, the ROS environment, real child processes."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

VENV = Path(sys.prefix)
REPO = Path(__file__).resolve().parent.parent
# ROS 2 from PyPI lives in the venv prefix; set before anything imports rclpy.
os.environ.setdefault("AMENT_PREFIX_PATH", str(VENV))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", str(REPO / ".ros_log"))
# Derived ONNX graphs of the tests' models go to a directory of this run, not the user's cache.
os.environ.setdefault("FAULT_MONITOR_CACHE_DIR", tempfile.mkdtemp(prefix="fault_monitor_test_cache_"))

from fault_monitor import processes as child_processes  # noqa: E402
from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id  # noqa: E402


def load_script(path: Path):
    """Import a script of the repository (tools/, dashboards/: folders of scripts, not packages) by its path."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def executable(name: str) -> str:
    """Path of one of the package's console scripts in the venv."""
    path = VENV / "bin" / name
    if not path.exists():
        pytest.fail(f"console script {name} missing from {path.parent}: run `make venv`")
    return str(path)


@pytest.fixture
def ros_domain():
    """Provide a ROS domain id no other concurrent run uses; released after the test."""
    domain = claim_domain_id()
    yield domain
    release_domain_id(domain)


@pytest.fixture
def ros_env(ros_domain) -> dict[str, str]:
    """Environment for child processes: localhost DDS in this test's domain."""
    return localhost_env(ros_domain)


@pytest.fixture
def rclpy_context(ros_domain):
    """Provide an initialised rclpy context in this test's domain (in-process nodes)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    rclpy.try_shutdown(context=context)


class Spinner:
    """An executor of `context` ('single', or the nodes' 'events') spinning `nodes` in a thread until close()."""

    def __init__(self, context, *nodes, timeout_s: float = 0.02, executor: str = "single") -> None:
        from fault_monitor.ros.run import make_executor

        self.executor = make_executor(executor, context)
        for node in nodes:
            self.executor.add_node(node)
        self.timeout_s = timeout_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=self.timeout_s)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


class Processes:
    """Child processes started by a test; all stopped (SIGINT, then SIGKILL) at its end."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, args: list[str], env: dict[str, str], name: str | None = None) -> subprocess.Popen:
        log = self.tmp_path / f"{name or Path(args[0]).name}.{len(self.procs)}.log"
        proc = child_processes.start(args, env, log, cwd=REPO)
        self.procs.append((proc, log))
        return proc

    @staticmethod
    def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
        return child_processes.stop(proc, timeout)

    @staticmethod
    def output(proc: subprocess.Popen) -> str:
        return Path(proc.log_path).read_text(errors="replace")  # type: ignore[attr-defined]

    def stop_all(self) -> None:
        for proc, _ in reversed(self.procs):
            self.stop(proc)


@pytest.fixture
def processes(tmp_path):
    procs = Processes(tmp_path)
    yield procs
    procs.stop_all()


# How long a test waits for a process to start, answer or say its first thing. A wait ends as soon
# as its condition holds, so this costs nothing when the machine is quick; on a starved one (CI, or
# 2 cores under 6 busy loops) the monitor took 65 s to print "monitoring" instead of 9 s.
STARTUP_S = 180.0


def wait_for(predicate, timeout: float, interval: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()
