"""Writes dashboards/fault_monitor.json, the Foxglove / Lichtblick layout of the fault monitor.

    .venv/bin/python dashboards/make_layout.py          (rewrites the layout)
    .venv/bin/python dashboards/make_layout.py --check  (exit 1 if the committed file is stale)

The layout is generated because it repeats the same panels for six joints and ten labels;
test/test_dashboard_layout.py checks that the committed file is this script's output and
that every message path names a real field of the topic's message type. It reads only
topics that the bridge forwards and that bags record (/fault_label, /diagnostics,
/fault_truth, /joint_states, /joint_commands), so it works live and on MCAP files.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fault_monitor.labels import HEALTHY, LABELS

HERE = Path(__file__).resolve().parent

LAYOUT_FILE = HERE / "fault_monitor.json"
JOINTS = ("shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint")
COLOURS = ("#4e98e2", "#f5774d", "#58b45b", "#d4af37", "#a57fd8", "#e0578e")
OK, FAULT, STALE = "#68e24a", "#f04848", "#a0a0a0"
POSITION_ERROR_TOPIC = "/studio_script/position_error"
TITLE_KEYS = ("foxglovePanelTitle", "lichtblickPanelTitle")  # Foxglove's and Lichtblick's name for a panel title

# Foxglove has no cross-topic arithmetic in a Plot path, so a user script computes
# reference - sensor, pairing the two JointState streams by header stamp (both carry the
# sample's stamp; the bridge's decimation keeps the same stamps on both).
POSITION_ERROR_SCRIPT = """\
// Position error per joint: /joint_commands.position - /joint_states.position, paired by header stamp.
import { Input } from "./types";

type Output = {
  header: { stamp: { sec: number; nsec: number }; frame_id: string };
  name: string[];
  position_error: number[];
};

export const inputs = ["/joint_states", "/joint_commands"];
export const output = "%s";

const pending = { states: new Map<string, any>(), commands: new Map<string, any>() };
const KEEP = 500; // stamps held while waiting for the other stream

function keyOf(msg: any): string {
  const stamp = msg.header.stamp;
  return `${stamp.sec}.${stamp.nsec ?? stamp.nanosec}`;
}

function remember(map: Map<string, any>, key: string, msg: any): void {
  map.set(key, msg);
  if (map.size > KEEP) map.delete(map.keys().next().value as string);
}

export default function script(event: Input<"/joint_states"> | Input<"/joint_commands">): Output | undefined {
  const msg = event.message as any;
  const key = keyOf(msg);
  const isState = event.topic === "/joint_states";
  const other = isState ? pending.commands : pending.states;
  const match = other.get(key);
  if (match === undefined) {
    remember(isState ? pending.states : pending.commands, key, msg);
    return undefined;
  }
  other.delete(key);
  const state = isState ? msg : match;
  const command = isState ? match : msg;
  const reference = new Map<string, number>();
  command.name.forEach((n: string, i: number) => reference.set(n, command.position[i]));
  const names: string[] = Array.from(state.name);
  return {
    header: { stamp: { sec: state.header.stamp.sec, nsec: state.header.stamp.nsec ?? state.header.stamp.nanosec },
              frame_id: "" },
    name: names,
    position_error: names.map((n, i) => (reference.get(n) ?? NaN) - state.position[i]),
  };
}
""" % POSITION_ERROR_TOPIC


def status_path(topic: str, joint: str, key: str) -> str:
    return f'{topic}.status[:]{{name=="{joint}"}}.values[:]{{key=="{key}"}}.value'


def indicator(joint: str) -> dict:
    """Show the current label of one joint, coloured: green healthy, red a fault, grey before any label."""
    rules = [{"operator": "=", "rawValue": label.code, "color": FAULT if label.is_fault else OK,
              "label": f"{joint}: {label.text}"} for label in LABELS]
    return {"path": status_path("/fault_label", joint, "label"), "style": "background", "fallbackColor": STALE,
            "fallbackLabel": f"{joint}: no label", "rules": rules}


def titled(title: str, config: dict) -> dict:
    return {key: title for key in TITLE_KEYS} | config


def series(path: str, label: str, colour: str) -> dict:
    return {"value": path, "enabled": True, "label": label, "color": colour, "timestampMethod": "receiveTime"}


def plot(title: str, paths: list[dict], y_min: float | None = None, y_max: float | None = None) -> dict:
    config = titled(title, {"paths": paths, "showLegend": True, "legendDisplay": "left",
                            "showPlotValuesInLegend": True, "showXAxisLabels": True, "showYAxisLabels": True,
                            "isSynced": True, "xAxisVal": "timestamp", "followingViewWidth": 30,
                            "sidebarDimension": 190})
    if y_min is not None:
        config["minYValue"] = y_min
    if y_max is not None:
        config["maxYValue"] = y_max
    return config


def split(first, second, direction: str, percentage: float) -> dict:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": percentage}


def stack(ids: list, direction: str):
    """Mosaic tree giving each panel an equal share."""
    if len(ids) == 1:
        return ids[0]
    return split(ids[0], stack(ids[1:], direction), direction, 100.0 / len(ids))


def build_layout() -> dict:
    panels: dict[str, dict] = {}
    indicators = []
    for j, joint in enumerate(JOINTS):
        panel_id = f"Indicator!label_{j}"
        panels[panel_id] = indicator(joint)
        indicators.append(panel_id)

    panels["StateTransitions!labels"] = titled("True (/fault_truth) vs predicted (/fault_label) label", {
        "isSynced": True, "showPoints": False,
        "paths": [p for joint in JOINTS for p in (
            {"value": status_path("/fault_truth", joint, "label"), "label": f"{joint} true",
             "enabled": True, "timestampMethod": "receiveTime"},
            {"value": status_path("/fault_label", joint, "label"), "label": f"{joint} predicted",
             "enabled": True, "timestampMethod": "receiveTime"})],
    })
    panels["Plot!confidence"] = plot("Confidence (/fault_label)", [
        series(status_path("/fault_label", joint, "confidence"), joint, COLOURS[j]) for j, joint in enumerate(JOINTS)],
        0, 1)
    panels["Plot!position_error"] = plot("Position error, reference - sensor (rad)", [
        series(f"{POSITION_ERROR_TOPIC}.position_error[{j}]", joint, COLOURS[j]) for j, joint in enumerate(JOINTS)])
    panels["Plot!torque"] = plot("Measured torque (N m, /joint_states.effort)", [
        series(f"/joint_states.effort[{j}]", joint, COLOURS[j]) for j, joint in enumerate(JOINTS)])
    panels["DiagnosticSummary!monitor"] = {"topicToRender": "/diagnostics", "minLevel": 0, "pinnedIds": [],
                                           "hardwareIdFilter": "", "sortByLevel": True, "secondsUntilStale": 5}
    # opens on the monitor's inference status (latency, model); any other entry is a click away
    panels["DiagnosticStatusPanel!monitor"] = {"topicToRender": "/diagnostics", "numericPrecision": 3,
                                               "secondsUntilStale": 5, "selectedHardwareId": "aubo_i3",
                                               "selectedName": "monitor: inference"}

    left = split(stack(indicators[:3], "row"), stack(indicators[3:], "row"), "column", 50)
    top = split(left, "StateTransitions!labels", "row", 45)
    plots = stack(["Plot!position_error", "Plot!torque", "Plot!confidence"], "row")
    diagnostics = split("DiagnosticSummary!monitor", "DiagnosticStatusPanel!monitor", "row", 50)
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {"position_error": {"name": "position_error", "sourceCode": POSITION_ERROR_SCRIPT}},
        "playbackConfig": {"speed": 1},
        "layout": split(split(top, plots, "column", 45), diagnostics, "column", 72),
    }


def render() -> str:
    return json.dumps(build_layout(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="fail if the committed layout differs from the output")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        if not LAYOUT_FILE.is_file() or LAYOUT_FILE.read_text() != text:
            print(f"{LAYOUT_FILE} is stale: run dashboards/make_layout.py", file=sys.stderr)
            return 1
        return 0
    LAYOUT_FILE.write_text(text)
    print(f"wrote {LAYOUT_FILE} ({len(build_layout()['configById'])} panels, healthy = {HEALTHY.code})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
