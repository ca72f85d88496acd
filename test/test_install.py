"""The distribution holds every package and file: checked on setup.py itself and on a built wheel.

`make` installs the package editable (pip -e), whose finder serves any module straight from
the checkout, so a package missing from the distribution (a folder without __init__.py)
works here and breaks every real install. These tests look at what an install gets.
"""

from __future__ import annotations

import os
import runpy
import pytest

from conftest import REPO
from install_space import PACKAGES, import_everything, wheel_install


def setup_arguments(monkeypatch) -> dict:
    """Return the keyword arguments setup.py passes to setuptools.setup (run from the checkout, as a build does)."""
    import setuptools

    captured: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(REPO)
    runpy.run_path(str(REPO / "setup.py"), run_name="__main__")
    return captured


def python_folders() -> set[str]:
    """Dotted names of the folders under the packages that hold Python files."""
    found = set()
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            if "__pycache__" not in path.parts:
                found.add(".".join(path.parent.relative_to(REPO).parts))
    return found


def test_every_folder_with_python_files_is_a_package_of_the_distribution(monkeypatch):
    packages = set(setup_arguments(monkeypatch)["packages"])
    missing = python_folders() - packages
    assert not missing, f"folders with .py files that setup.py does not ship (no __init__.py?): {sorted(missing)}"
    assert packages <= python_folders() | set(PACKAGES)


def test_setup_data_files_and_entry_points_exist(monkeypatch):
    arguments = setup_arguments(monkeypatch)
    for target, files in arguments["data_files"]:
        assert files, f"no file matched for {target}"
        for name in files:
            assert (REPO / name).is_file(), name
    for line in arguments["entry_points"]["console_scripts"]:
        module, function = line.split("=")[1].strip().split(":")
        path = REPO / (module.replace(".", "/") + ".py")
        assert path.is_file() and f"def {function}(" in path.read_text(), line
    for package, patterns in arguments["package_data"].items():
        for pattern in patterns:
            assert list((REPO / package.replace(".", "/")).glob(pattern)), f"{package}: {pattern} matches nothing"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    return wheel_install(tmp_path_factory)


def test_every_module_imports_from_the_installed_wheel(wheel, tmp_path):
    report = import_everything(wheel.site_packages, wheel.environment(dict(os.environ)), tmp_path)
    assert not report["failed"], "\n".join(f"{name}:\n{trace}" for name, trace in report["failed"].items())
    assert not report["outside"], report["outside"]
    assert not report["forbidden"], f"modules loaded from the checkout: {report['forbidden']}"
    assert python_folders() <= set(report["imported"])  # every package, its __init__ included


def test_the_wheel_holds_the_package_data_and_shipped_files(wheel):
    static = REPO / "fault_monitor" / "dashboards" / "static"
    installed = wheel.site_packages / "fault_monitor" / "dashboards" / "static"
    assert installed.is_dir(), "fault_monitor/dashboards/static missing from the wheel (package_data)"
    for source in static.iterdir():
        assert (installed / source.name).read_bytes() == source.read_bytes(), source.name
    share = wheel.prefix / "share" / "fault_monitor"
    for relative in ("package.xml", "models/aubo_i3.urdf", "models/dcnn.pt", "config/monitor.yaml"):
        assert (share / relative).is_file(), f"share/fault_monitor/{relative} missing from the wheel's data files"
