"""ament_python package fault_monitor: holds the Python packages fault_monitor and sim_joint."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "fault_monitor"

EXECUTABLES = {
    "sim_joint": "sim_joint.node:main",
    "generate_dataset": "sim_joint.generate_dataset:main",
    "monitor": "fault_monitor.ros.monitor_node:main",
    "train": "fault_monitor.train:main",
    "calibrate": "fault_monitor.calibrate:main",
    "evaluate": "fault_monitor.evaluate:main",
    "record": "fault_monitor.ros.record_node:main",
    "replay": "fault_monitor.replay.cli:main",
    "generate_bags": "fault_monitor.generate_bags:main",
    "dashboard_bridge": "fault_monitor.dashboards.bridge_node:main",
    "dashboard": "fault_monitor.dashboards.status_page_node:main",
    "demo": "fault_monitor.demo:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["fault_monitor", "fault_monitor.*", "sim_joint", "sim_joint.*"]),
    package_data={"fault_monitor.dashboards": ["static/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/models", glob("models/*.urdf") + glob("models/*.pt") + glob("models/*.json")),
        (f"share/{PACKAGE}/dashboards", glob("dashboards/*.json")),
        (f"share/{PACKAGE}/bags/scenarios", glob("bags/scenarios/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="fault_monitor developers",
    maintainer_email="fault-monitor@example.com",
    description="Online sensor/actuator fault diagnosis for robot joints with a deep 1-D CNN.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
