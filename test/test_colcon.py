"""The package builds with colcon (ament_python) and its executables run from the install space."""

import shutil
import subprocess
import sys
from pathlib import Path

from conftest import REPO, VENV

SOURCES = ["package.xml", "setup.py", "setup.cfg", "resource", "fault_monitor", "sim_joint", "config", "models",
           "dashboards"]


def test_colcon_build_then_sim_joint_help_from_the_sourced_install(tmp_path):
    src = tmp_path / "ws" / "src" / "fault_monitor"
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        elif path.exists():
            shutil.copy2(path, src / name)
    ws = tmp_path / "ws"
    build = subprocess.run([str(VENV / "bin" / "colcon"), "build", "--base-paths", "src"], cwd=ws,
                           capture_output=True, text=True, timeout=240)
    assert build.returncode == 0, build.stdout + build.stderr
    install = ws / "install"
    lib = install / "fault_monitor" / "lib" / "fault_monitor"
    setup_py = (REPO / "setup.py").read_text()
    for name in ("sim_joint", "monitor", "generate_dataset", "train", "evaluate", "replay", "record",
                 "generate_bags", "dashboard_bridge", "dashboard", "demo"):
        assert (lib / name).exists(), f"{name} missing from lib/fault_monitor (ros2 run would not find it)"
        assert f'"{name}"' in setup_py
    share = install / "fault_monitor" / "share" / "fault_monitor"
    assert (share / "package.xml").exists() and (share / "models" / "aubo_i3.urdf").exists()
    assert (install / "fault_monitor" / "share" / "ament_index" / "resource_index" / "packages" / "fault_monitor").exists()
    run = subprocess.run(["bash", "-c", f". {install}/setup.sh && {lib}/sim_joint --help"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=60,
                         env={"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": str(tmp_path),
                              "AMENT_PREFIX_PATH": str(VENV)})
    assert run.returncode == 0, run.stderr
    assert "sim_joint" in run.stdout and "fault.wrist1_joint" in run.stdout
