"""The /fault_label and /fault_truth contracts as stock diagnostic_msgs/DiagnosticArray.

/fault_label (published by `monitor`, written by `replay`), one DiagnosticStatus per
monitored joint:
  name         joint name               hardware_id  robot name (parameter)
  level        OK: F10 healthy; ERROR: a fault (also a sensor fault found without
               /joint_commands); WARN: low confidence, insufficient data, no reference,
               or sensor-side only with the sensor healthy; STALE: no data within the timeout
  message      e.g. "F6 actuator_offset", "F6 actuator_offset (F8 indistinguishable on
               shoulder_joint)", "sensor healthy; actuator not assessed (no /joint_commands)"
  values       label, class_id, confidence, p_F1 .. p_F10, raw_label, since,
               window_start, window_end, latency_ms, state, ambiguous_with, latched, held_by
               ambiguous_with: comma-separated labels the physics cannot tell from `label`
               on this joint in this window ("" when none; never set for F10: the per-joint
               table in /diagnostics says where healthy and an offset look alike);
               latched: "true" when the label is an offset seen at its onset and invisible
               since (pipeline/tracker.py says how the latch clears);
               held_by: the joint whose fault holds this joint's new fault back (raw_label
               says which; the message says why; "" when none; pipeline/tracker.py's holds)
header.stamp is the sensor time of the window's last sample (STALE messages: the newest sample
seen, 0 before the first, so they may repeat a stamp). Stamps in values are
"<sec>.<nanosec:09d>" strings; probabilities and confidence have 4 decimals.

/fault_truth (published by `sim_joint`, in bags), one DiagnosticStatus per joint:
  name joint, hardware_id robot, level OK healthy / ERROR fault, message "F6 actuator_offset",
  values label, class_id, sensor_gain, sensor_offset, actuator_gain, actuator_offset, since.
Published whenever the truth changes and at 1 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from fault_monitor.labels import CODES, FaultLabel, get_label
from fault_monitor.ros.stamps import level_byte, stamp_text, to_time
from fault_monitor.verdict import JointVerdict, Level

FAULT_LABEL_KEYS = ("label", "class_id", "confidence", *(f"p_{c}" for c in CODES), "raw_label", "since",
                    "window_start", "window_end", "latency_ms", "state", "ambiguous_with", "latched",
                    "held_by")
FAULT_TRUTH_KEYS = ("label", "class_id", "sensor_gain", "sensor_offset", "actuator_gain", "actuator_offset", "since")


def verdict_status(verdict: JointVerdict, hardware_id: str) -> DiagnosticStatus:
    label = verdict.label
    raw = verdict.raw_label
    values = {
        "label": label.code if label else "",
        "class_id": str(label.class_id) if label else "",
        "confidence": f"{verdict.confidence:.4f}",
    }
    probabilities = verdict.probabilities or (0.0,) * len(CODES)
    values |= {f"p_{code}": f"{p:.4f}" for code, p in zip(CODES, probabilities)}
    values |= {
        "raw_label": raw.code if raw else "",
        "since": stamp_text(verdict.since_ns),
        "window_start": stamp_text(verdict.window_start_ns),
        "window_end": stamp_text(verdict.window_end_ns),
        "latency_ms": f"{verdict.latency_ms:.3f}",
        "state": verdict.state.value,
        "ambiguous_with": ",".join(label.code for label in verdict.ambiguous_with),
        "latched": "true" if verdict.latched else "false",
        "held_by": verdict.held_by,
    }
    return DiagnosticStatus(level=level_byte(verdict.level), name=verdict.joint, message=verdict.message,
                            hardware_id=hardware_id, values=[KeyValue(key=k, value=v) for k, v in values.items()])


def fault_label_message(verdicts: list[JointVerdict], hardware_id: str, stamp_ns: int) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = to_time(stamp_ns)
    msg.status = [verdict_status(v, hardware_id) for v in verdicts]
    return msg


@dataclass(frozen=True)
class TruthEntry:
    """Injected ground truth of one joint (as sim_joint publishes it)."""

    joint: str
    label: FaultLabel
    sensor_gain: float = 1.0
    sensor_offset: float = 0.0
    actuator_gain: float = 1.0
    actuator_offset: float = 0.0
    since_ns: int = 0


def fault_truth_message(entries: list[TruthEntry], hardware_id: str, stamp_ns: int) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = to_time(stamp_ns)
    for e in entries:
        values = {"label": e.label.code, "class_id": str(e.label.class_id), "sensor_gain": f"{e.sensor_gain:.6g}",
                  "sensor_offset": f"{e.sensor_offset:.6g}", "actuator_gain": f"{e.actuator_gain:.6g}",
                  "actuator_offset": f"{e.actuator_offset:.6g}", "since": stamp_text(e.since_ns)}
        msg.status.append(DiagnosticStatus(
            level=level_byte(Level.ERROR if e.label.is_fault else Level.OK), name=e.joint, message=e.label.text,
            hardware_id=hardware_id, values=[KeyValue(key=k, value=v) for k, v in values.items()]))
    return msg


def status_values(status) -> dict[str, str]:
    """Return the KeyValue list of a DiagnosticStatus (rclpy or rosbags object) as a dict."""
    return {kv.key: kv.value for kv in status.values}


def labels_by_joint(msg) -> dict[str, FaultLabel | None]:
    """Return the current label per joint from a /fault_label or /fault_truth message (None: no label)."""
    out = {}
    for status in msg.status:
        code = status_values(status).get("label", "")
        out[status.name] = get_label(code) if code else None
    return out
