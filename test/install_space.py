"""The package built as a user builds it, once per test session: colcon (no symlinks) and a wheel.

Both build from a copy of the sources in a temporary directory (the checkout is never
written), and everything built is run or imported through isolated_python.py, so that the
venv's editable install cannot supply what the build left out.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

VENV = Path(sys.prefix)
REPO = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
PACKAGE = "fault_monitor"
PACKAGES = ("fault_monitor", "sim_joint")
SOURCES = ["package.xml", "setup.py", "setup.cfg", "resource", "fault_monitor", "sim_joint", "config", "models",
           "dashboards", "bags/scenarios"]
PYTHON_DIR = f"python{sys.version_info.major}.{sys.version_info.minor}"
_built: dict[str, object] = {}


def copy_sources(destination: Path) -> Path:
    """Copy the files a build reads, without caches."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    destination.mkdir(parents=True, exist_ok=True)
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, destination / name, ignore=ignore)
        elif path.exists():
            shutil.copy2(path, destination / name)
    return destination


def isolated(import_dirs: list[str], *command: str) -> list[str]:
    """Build a command that runs `command` (a Python file and its arguments) in isolation.

    Only `import_dirs` and the venv's third-party packages are importable.
    """
    return [str(VENV / "bin" / "python"), "-I", "-S", str(HERE / "isolated_python.py"), *import_dirs, "--",
            *command]


def import_everything(site_dir: Path, env: dict[str, str], cwd: Path) -> dict:
    """Import every module under site_dir's packages in one isolated process; its JSON report."""
    packages = [f"{name}:{REPO / name}" for name in PACKAGES]
    result = subprocess.run(isolated([str(site_dir)], str(HERE / "import_all.py"), str(site_dir), *packages),
                            env=env, cwd=cwd, capture_output=True, text=True, timeout=300)
    lines = result.stdout.strip().splitlines()
    assert lines, f"import_all printed nothing (status {result.returncode}):\n{result.stderr}"
    return json.loads(lines[-1])


@dataclass(frozen=True)
class InstallSpace:
    """A colcon install space (install/) with the package installed in install/fault_monitor."""

    root: Path

    @property
    def prefix(self) -> Path:
        return self.root / PACKAGE

    @property
    def lib(self) -> Path:
        return self.prefix / "lib" / PACKAGE

    @property
    def share(self) -> Path:
        return self.prefix / "share" / PACKAGE

    @property
    def site_packages(self) -> Path:
        return self.prefix / "lib" / PYTHON_DIR / "site-packages"

    def environment(self, base: dict[str, str]) -> dict[str, str]:
        """Return `base` after sourcing install/setup.sh, with the venv's ROS (where ROS lives here) behind it."""
        base = dict(base, AMENT_PREFIX_PATH=str(VENV))
        base.pop("PYTHONPATH", None)
        dump = subprocess.run(["bash", "-c", f". {self.root}/setup.sh && env -0"], env=base, capture_output=True,
                              timeout=60, check=True).stdout.decode()
        return dict(item.split("=", 1) for item in dump.split("\0") if "=" in item)

    def python(self, *command: str, env: dict[str, str]) -> list[str]:
        """Python running `command` (a file and its arguments) with env's PYTHONPATH (from environment())."""
        return isolated([d for d in env.get("PYTHONPATH", "").split(":") if d], *command)

    def command(self, executable: str, *args: str, env: dict[str, str]) -> list[str]:
        """`ros2 run fault_monitor <executable> args` in the environment `env` (from environment())."""
        return self.python(str(self.lib / executable), *args, env=env)


@contextmanager
def built_once(tmp_path_factory, name: str):
    """Yield (directory, done): the directory a build of `name` goes to and whether it is built already.

    Under pytest-xdist every worker has its own basetemp below one shared directory: the first
    worker to get here builds while the others wait on the lock, then they all use its result.
    """
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    directory, stamp = root / name, root / f"{name}.built"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = stamp.exists()
        if not done:   # a clean start, also after a caller whose build failed
            shutil.rmtree(directory, ignore_errors=True)
            directory.mkdir()
        yield directory, done
        stamp.touch()   # not reached when the build's assertion failed: the next caller tries again


def colcon_install(tmp_path_factory) -> InstallSpace:
    """Build a copy of the sources with colcon, without --symlink-install; built once per session."""
    if "colcon" not in _built:
        with built_once(tmp_path_factory, "colcon_ws") as (ws, done):
            if not done:
                copy_sources(ws / "src" / PACKAGE)
                build = subprocess.run([str(VENV / "bin" / "colcon"), "build", "--base-paths", "src"], cwd=ws,
                                       capture_output=True, text=True, timeout=600, env=_build_env())
                assert build.returncode == 0, build.stdout + build.stderr
        _built["colcon"] = InstallSpace(ws / "install")
    return _built["colcon"]  # type: ignore[return-value]


@dataclass(frozen=True)
class WheelInstall:
    """A wheel installed by pip into its own prefix (bin/, lib/pythonX.Y/site-packages, share/)."""

    prefix: Path

    @property
    def site_packages(self) -> Path:
        return self.prefix / "lib" / PYTHON_DIR / "site-packages"

    def environment(self, base: dict[str, str]) -> dict[str, str]:
        """Return `base` with the prefix in front of the venv's ROS on AMENT_PREFIX_PATH, as a ROS user sets it."""
        return dict(base, AMENT_PREFIX_PATH=f"{self.prefix}:{VENV}")


def wheel_install(tmp_path_factory) -> WheelInstall:
    """Build a wheel from a copy of the sources and install it with pip into a fresh prefix; built once."""
    if "wheel" not in _built:
        with built_once(tmp_path_factory, "wheel") as (base, done):
            if not done:
                _build_and_install_wheel(base)
        _built["wheel"] = WheelInstall(base / "prefix")
    return _built["wheel"]  # type: ignore[return-value]


def _build_and_install_wheel(base: Path) -> None:
    """Build the wheel into base/dist and pip-install it into base/prefix."""
    src = copy_sources(base / "src")
    pip = [str(VENV / "bin" / "python"), "-m", "pip", "--disable-pip-version-check", "--no-input"]
    built = subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(base / "dist"), str(src)],
                           cwd=base, capture_output=True, text=True, timeout=600, env=_build_env())
    assert built.returncode == 0, built.stdout + built.stderr
    wheels = list((base / "dist").glob("*.whl"))
    assert len(wheels) == 1, wheels
    prefix = base / "prefix"
    # The base interpreter's pip with --ignore-installed: pip run from the venv would first
    # uninstall the venv's own (editable) fault_monitor, breaking every other process using it.
    base_pip = [getattr(sys, "_base_executable", sys.executable), *pip[1:]]
    installed = subprocess.run([*base_pip, "install", "--no-deps", "--no-index", "--ignore-installed", "--prefix",
                                str(prefix), str(wheels[0])], cwd=base, capture_output=True, text=True,
                               timeout=300, env=_build_env())
    assert installed.returncode == 0, installed.stdout + installed.stderr
    assert "Uninstalling" not in installed.stdout, installed.stdout


def _build_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["AMENT_PREFIX_PATH"] = str(VENV)
    return env
