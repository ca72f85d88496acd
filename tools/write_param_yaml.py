"""Write config/<node>.yaml and docs/parameters.md from the nodes' parameter tables (one source of truth).

    .venv/bin/python tools/write_param_yaml.py     # rewrites config/sim_joint.yaml, config/monitor.yaml
                                                   # and docs/parameters.md
test/test_config.py fails when the files and the tables disagree.
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

YAML_NODES = ("sim_joint", "monitor")
DOC = REPO / "docs" / "parameters.md"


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
    """Every node's parameter table, by node name."""
    from fault_monitor.dashboards.bridge_node import PARAMETERS as BRIDGE
    from fault_monitor.dashboards.status_page_node import PARAMETERS as PAGE
    from fault_monitor.ros.monitor_node import PARAMETERS as MONITOR
    from sim_joint.interface import PARAMETERS as SIM

    return {"sim_joint": SIM, "monitor": MONITOR, "dashboard_bridge": BRIDGE, "dashboard": PAGE}


def cell(text: str) -> str:
    return text.replace("|", "\\|")


def allowed(spec) -> str:
    """Return the rule in words; a validator without one is described by the parameter's description."""
    return spec.constraints or ("checked on set" if spec.validate is not None else "")


def parameter_table(specs) -> list[str]:
    from fault_monitor.ros.params import type_name

    rows = ["| parameter | type | default | allowed | at run time | description |", "|---|---|---|---|---|---|"]
    for s in specs:
        rows.append(f"| `{s.name}` | {type_name(s.default)} | `{cell(yaml_value(s.default))}` | "
                    f"{cell(allowed(s))} | {'read-only' if s.read_only else 'can be set'} | "
                    f"{cell(s.description)} |")
    return rows


def topics():
    """(node, topic, direction, type, QoS profile) of the topics whose QoS is part of the contract."""
    from fault_monitor.ros.qos import DIAGNOSTICS_QOS, FAULT_LABEL_QOS, JOINT_INPUT_QOS
    from sim_joint.interface import STREAM_QOS, TRUTH_QOS

    return [("sim_joint", "/joint_states", "publishes", "sensor_msgs/JointState", STREAM_QOS),
            ("sim_joint", "/joint_commands", "publishes", "sensor_msgs/JointState", STREAM_QOS),
            ("sim_joint", "/fault_truth", "publishes", "diagnostic_msgs/DiagnosticArray", TRUTH_QOS),
            ("monitor", "/joint_states, /joint_commands", "subscribes", "sensor_msgs/JointState", JOINT_INPUT_QOS),
            ("monitor", "/fault_label", "publishes", "diagnostic_msgs/DiagnosticArray", FAULT_LABEL_QOS),
            ("monitor", "/diagnostics", "publishes", "diagnostic_msgs/DiagnosticArray", DIAGNOSTICS_QOS)]


def topic_table() -> list[str]:
    rows = ["| node | topic | | type | reliability | durability | history |", "|---|---|---|---|---|---|---|"]
    for node, topic, direction, msg_type, qos in topics():
        rows.append(f"| `{node}` | `{topic}` | {direction} | `{msg_type}` | {qos.reliability.name.lower()} | "
                    f"{qos.durability.name.lower()} | keep last {qos.depth} |")
    return rows


def render_doc(node_tables) -> str:
    lines = ["# Parameters and topics of the nodes", "",
             "Generated from the nodes' parameter tables by `tools/write_param_yaml.py` (test/test_config.py "
             "fails when this file is stale). `ros2 param describe` shows the same descriptions, ranges and "
             "read-only flags; a value outside its range, of the wrong type or non-finite is refused with the "
             "reason, at startup (the node exits with status 2, naming the parameter) and at run time. "
             "Every node also accepts the standard `use_sim_time` (rclpy declares it): the tables say what it "
             "does where it matters.", "",
             "    ros2 run fault_monitor <node> --ros-args --params-file FILE -p name:=value -r from:=to", ""]
    for node, specs in node_tables.items():
        lines += [f"## `{node}`", ""]
        if node in YAML_NODES:
            lines += [f"Defaults as a parameter file: [config/{node}.yaml](../config/{node}.yaml).", ""]
        lines += parameter_table(specs) + [""]
    lines += ["## Topics and their QoS", "",
              "`/fault_label` keeps the last messages for late joiners: a subscriber asking for transient local "
              "durability (with the same reliable, keep-last profile) gets up to that history at once; volatile "
              "subscribers match too. sim_joint and monitor name their topics relatively, so `-r` and namespaces "
              "remap them. The monitor's inputs are reliable; with `input_reliability` auto (the default) a stream "
              "whose publisher offers only best effort (a driver's SensorDataQoS) is subscribed again best effort, "
              "since DDS never matches a reliable reader with a best-effort writer.",
              ""] + topic_table()
    return "\n".join(lines) + "\n"


def main() -> None:
    node_tables = tables()
    for node in YAML_NODES:
        (REPO / "config" / f"{node}.yaml").write_text(render(node, node_tables[node]))
        print(f"wrote config/{node}.yaml")
    DOC.write_text(render_doc(node_tables))
    print(f"wrote {DOC.relative_to(REPO)}")


if __name__ == "__main__":
    main()
