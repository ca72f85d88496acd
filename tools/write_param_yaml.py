"""Write config/<node>.yaml from the nodes' parameter tables (one source of truth).

    .venv/bin/python tools/write_param_yaml.py     # rewrites config/sim_joint.yaml and config/monitor.yaml
test/test_config.py fails when the files and the tables disagree.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def render(node: str, specs) -> str:
    lines = [f"# Parameters of `{node}` with their defaults: generated from the node's parameter table",
             "# by tools/write_param_yaml.py. Use:  ros2 run fault_monitor " + node + " --ros-args --params-file "
             f"config/{node}.yaml", f"{node}:", "  ros__parameters:"]
    for spec in specs:
        lines.append(f"    # {spec.description}{' (read-only)' if spec.read_only else ''}")
        lines.append(f"    {spec.name}: {yaml_value(spec.default)}")
    return "\n".join(lines) + "\n"


def yaml_value(value) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(yaml_value(v) for v in value) + "]"
    return repr(value)


def tables():
    from fault_monitor.ros.monitor_node import PARAMETERS as MONITOR
    from sim_joint.node import PARAMETERS as SIM

    return {"sim_joint": SIM, "monitor": MONITOR}


def main() -> None:
    for node, specs in tables().items():
        (REPO / "config" / f"{node}.yaml").write_text(render(node, specs))
        print(f"wrote config/{node}.yaml")


if __name__ == "__main__":
    main()
