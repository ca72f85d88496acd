"""dashboards/fault_monitor.json: generated, complete, and every message path names a real field."""

import json
import re

import pytest

from conftest import REPO, load_script

from fault_monitor.dashboards.streams import DEFAULT_TOPICS, KNOWN_TYPES
from fault_monitor.labels import CODES
from fault_monitor.ros.msg_types import message_class

LAYOUT = REPO / "dashboards" / "fault_monitor.json"


def load_generator():
    return load_script(REPO / "dashboards" / "make_layout.py")


@pytest.fixture(scope="module")
def layout():
    return json.loads(LAYOUT.read_text())


def test_committed_layout_is_the_generator_output():
    assert LAYOUT.read_text() == load_generator().render(), "run dashboards/make_layout.py"


def panel_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return panel_ids(node["first"]) + panel_ids(node["second"])


def test_every_panel_is_placed_once_and_configured(layout):
    placed = panel_ids(layout["layout"])
    assert sorted(placed) == sorted(layout["configById"]) and len(set(placed)) == len(placed)
    kinds = {panel.split("!")[0] for panel in placed}
    assert {"Indicator", "StateTransitions", "Plot", "DiagnosticSummary", "DiagnosticStatusPanel"} <= kinds
    indicators = [c for p, c in layout["configById"].items() if p.startswith("Indicator!")]
    assert len(indicators) == 6
    assert all(sorted(r["rawValue"] for r in c["rules"]) == sorted(CODES) for c in indicators)


def message_paths(layout) -> list[str]:
    paths = []
    for config in layout["configById"].values():
        if "path" in config:
            paths.append(config["path"])
        paths += [p["value"] for p in config.get("paths", [])]
    return paths


def check_field_path(type_name: str, fields: list[str]) -> None:
    """Walk field names through the installed message classes."""
    cls = message_class(type_name)
    for field in fields:
        types = cls.get_fields_and_field_types()
        assert field in types, f"{cls.__name__} has no field {field!r} (fields: {sorted(types)})"
        inner = re.sub(r"^sequence<(.*?)(, \d+)?>$", r"\1", types[field])
        inner = re.sub(r"\[\d*\]$", "", inner)
        if "/" in inner:
            package, name = inner.split("/")
            cls = message_class(f"{package}/msg/{name}")


def test_every_message_path_names_a_forwarded_topic_and_real_fields(layout):
    script_output = load_generator().POSITION_ERROR_TOPIC
    script = layout["userNodes"]["position_error"]["sourceCode"]
    for path in message_paths(layout):
        topic, _, rest = path.partition(".")
        fields = [re.sub(r"\[.*?\]$", "", part) for part in re.sub(r"\{[^}]*\}", "", rest).split(".") if part]
        if topic == script_output:
            assert all(f"{field}:" in script for field in fields), path
            continue
        assert topic in DEFAULT_TOPICS, f"{path}: {topic} is not forwarded by dashboard_bridge"
        check_field_path(KNOWN_TYPES[topic], fields)
        for key in re.findall(r'\{key=="(\w+)"\}', path):
            assert key in ("label", "confidence"), path


def test_user_script_reads_forwarded_topics_and_publishes_under_studio_script(layout):
    script = layout["userNodes"]["position_error"]["sourceCode"]
    inputs = json.loads(re.search(r"export const inputs = (\[.*?\]);", script).group(1))
    assert set(inputs) == {"/joint_states", "/joint_commands"}
    assert re.search(r'export const output = "(/studio_script/[a-z_]+)";', script)
