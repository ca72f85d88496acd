"""Linters as tests, the way ROS packages run ament_flake8 and ament_pep257 (config: setup.cfg)."""

import subprocess
import sys

from conftest import REPO

TREES = ["fault_monitor", "sim_joint", "bench", "tools", "test", "dashboards", "setup.py"]


def run(tool: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", tool, *args], cwd=REPO, capture_output=True, text=True, timeout=300)


def test_flake8():
    result = run("flake8", *TREES)
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-2000:]


def test_pep257():
    result = run("pydocstyle", *[t for t in TREES if t != "setup.py"])
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-2000:]
