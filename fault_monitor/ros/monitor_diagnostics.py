"""The monitor's /diagnostics content, diagnostic_updater style, built from pipeline counters.

A plain task class (like diagnostic_common_diagnostics' CpuTask): the node calls `record`
after each /fault_label and `message` from its 1 Hz timer; tests call both without
spinning. Status names are "<node>: <task>" and stable, hardware_id the robot name.
"""

from __future__ import annotations

import math
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

import numpy as np

from fault_monitor.model_io import describe_operating_point
from fault_monitor.observability import HIDDEN_MODES, offset_signatures
from fault_monitor.pipeline import STREAMS, MonitorPipeline
from fault_monitor.robot_model import RobotModel
from fault_monitor.ros.input_reliability import InputReliability
from fault_monitor.ros.input_stall import InputStall
from fault_monitor.ros.stamps import level_byte, to_time
from fault_monitor.stats import percentile
from fault_monitor.verdict import JointVerdict, Level

MODEL_RATE_HZ = 1000.0
TWINS = {"sensor_offset_after_onset": "F2 reads as F10 and F8 as F6 once the onset has passed",
         "sensor_gain": "F1 reads as F10, F5 as F4, F9 as F6 (too little motion)",
         "sensor_gain_vs_offset": "F1 reads as F2 and F9 as F8 (the angle barely moves)",
         "actuator_gain": "F4 reads as F10 (no torque demanded)",
         "actuator_gain_vs_offset": "F4 reads as F6 (constant torque)",
         "actuator": "no actuator diagnosis (no /joint_commands)"}


def static_offset_table(robot: RobotModel) -> dict[str, str]:
    """Per joint, from the model over sampled poses: the torque change a 1 degree sensor offset causes."""
    signature = offset_signatures(robot, poses=500)
    return {f"offset_1deg_torque_{joint}":
            f"median {np.median(signature[:, j]):.4f} N m, max {signature[:, j].max():.4f}"
            + (" (never visible: the dynamics ignore this angle)" if signature[:, j].max() < 1e-4 else "")
            for j, joint in enumerate(robot.joints)}


def _status(level: Level, name: str, message: str, hardware_id: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level_byte(level), name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


class DiagnosticsTask:
    def __init__(self, node_name: str, hardware_id: str, pipeline: MonitorPipeline,
                 robot: RobotModel | None = None, inputs: dict[str, InputReliability] | None = None,
                 stalls: dict[str, InputStall] | None = None) -> None:
        self.node_name = node_name
        self.inputs = inputs or {}
        self.stalls = stalls or {}
        self.hardware_id = hardware_id
        self.pipeline = pipeline
        self.robot = robot
        self.robot_problem = ""
        self.static_offsets = static_offset_table(robot) if robot is not None else {}
        self.latest: dict[str, JointVerdict] = {}
        self.label_latency_ms: deque[float] = deque(maxlen=2000)
        self.labels_published = 0
        self._last_counts = {s: 0 for s in STREAMS}
        self._last_time_ns = 0
        self._last_problems = {s: 0 for s in STREAMS}

    def record(self, verdicts: list[JointVerdict]) -> None:
        self.labels_published += 1
        for v in verdicts:
            self.latest[v.joint] = v
        if verdicts and math.isfinite(verdicts[0].latency_ms):
            self.label_latency_ms.append(verdicts[0].latency_ms)

    def _stream_status(self, stream: str, elapsed_s: float) -> DiagnosticStatus:
        c = self.pipeline.streams[stream].counters
        rate = (c.messages - self._last_counts[stream]) / elapsed_s if elapsed_s > 0 else 0.0
        self._last_counts[stream] = c.messages
        problems = sum(c.rejected.values()) + c.gaps + c.out_of_order + c.restarts + c.jumps_forward + c.stalls
        new_problems = problems - self._last_problems[stream]
        self._last_problems[stream] = problems
        reliability = self.inputs.get(stream)
        qos_problem = reliability.problem() if reliability is not None else ""
        stall = self.stalls.get(stream)
        if c.messages == 0 or rate == 0.0:
            level = Level.STALE if stream == "joint_states" else Level.WARN
            message = "no messages" if stream == "joint_states" else \
                "no messages: sensor-side diagnosis only (no actuator claims)"
            why = "; ".join(x for x in (qos_problem, stall.describe() if stall is not None else "") if x)
            message += f" ({why})" if why else ""
        elif rate < 0.9 * MODEL_RATE_HZ or rate > 1.1 * MODEL_RATE_HZ:
            level, message = Level.WARN, (f"{rate:.0f} Hz; the model needs {MODEL_RATE_HZ:.0f} Hz (samples 1 ms "
                                          "apart): windows will not fill and no label is given")
        elif new_problems:
            level, message = Level.WARN, f"{new_problems} input problem(s) in the last period"
        else:
            level, message = Level.OK, f"{rate:.0f} Hz"
        values = {"rate_hz": f"{rate:.1f}", "model_rate_hz": f"{MODEL_RATE_HZ:.0f}"}
        if reliability is not None:
            values |= {"reliability": reliability.describe(),
                       "incompatible_publishers": reliability.incompatible_publishers}
        if stall is not None:
            values |= {"matched_publishers": stall.publishers, "resubscribed_unfed": stall.resubscriptions}
        values |= {k: v for k, v in c.as_dict().items()
                   if k not in ("rejected", "first_arrival_ns", "last_arrival_ns")}
        values |= {f"rejected_{reason}": n for reason, n in c.rejected.items()}
        return _status(level, f"{self.node_name}: input {stream}", message, self.hardware_id, values)

    def _buffers_status(self) -> DiagnosticStatus:
        p = self.pipeline
        fill = p.buffer_fill()
        full = min(fill) >= 1.0
        stage = p.classifier
        return _status(Level.OK if full else Level.WARN, f"{self.node_name}: buffers",
                       "all windows complete" if full else "some windows incomplete (start-up or gap)",
                       self.hardware_id,
                       {f"fill_{j}": f"{f:.3f}" for j, f in zip(p.joints, fill)} |
                       {"window": p.window, "windows_classified": stage.windows_classified,
                        "windows_incomplete": stage.windows_incomplete,
                        "windows_sensor_only": stage.windows_sensor_only,
                        "residual_samples": p.features.samples_processed, "residual_stretches": p.features.stretches})

    def _inference_status(self) -> DiagnosticStatus:
        p = self.pipeline
        inf50, inf99 = p.classifier.inference_percentiles()
        lat = list(self.label_latency_ms)
        return _status(Level.OK, f"{self.node_name}: inference", p.model.model_id, self.hardware_id, {
            "model_id": p.model.model_id, "model_file": p.model.path.name, "input": p.spec.kind,
            "backend": p.model.backend.describe() if p.model.backend is not None else "torch",
            "operating_point_alpha": describe_operating_point(p.model.meta.get("operating_point")),
            "window": p.window, "hop_ms": p.config.hop, "debounce": p.config.debounce,
            "inference_ms_p50": f"{inf50:.3f}", "inference_ms_p99": f"{inf99:.3f}",
            "latency_ms_p50": f"{percentile(lat, 50):.3f}", "latency_ms_p99": f"{percentile(lat, 99):.3f}",
            "labels_published": self.labels_published})

    def _observability_status(self) -> DiagnosticStatus:
        values = {}
        for j, joint in enumerate(self.pipeline.joints):
            hidden = self.pipeline.tracker.tracks[j].hidden
            if hidden is None:
                values[joint] = "not classified yet"
                continue
            said = [TWINS[m] for m, h in zip(HIDDEN_MODES, hidden) if h and m in TWINS]
            values[joint] = "; ".join(said) if said else "every fault class distinguishable"
        values |= self.static_offsets
        rule = self.pipeline.model.observability
        values["offset_rule_out"] = (f"on: an offset claim the window's estimate excludes counts as healthy once the "
                                     f"sensor fit has {rule.offset_rule_out_settle_s:g} s since it last restarted"
                                     if rule.offset_rule_out else "off")
        robot = self.robot
        values["robot_model"] = robot.source if robot else "none (Eq. 12 input)"
        if robot is not None:
            values["payload_kg"] = f"{robot.parameters.payload_kg:g}"
            values["calibration"] = robot.calibration_note
        level = Level.WARN if self.robot_problem else Level.OK
        message = self.robot_problem or "what the residuals can see, per joint (latest window)"
        return _status(level, f"{self.node_name}: observability", message[:300], self.hardware_id, values)

    def _joint_status(self, joint: str) -> DiagnosticStatus:
        v = self.latest.get(joint)
        name = f"{self.node_name}: joint {joint}"
        if v is None:
            return _status(Level.STALE, name, "no verdict yet", self.hardware_id, {})
        return _status(v.level, name, v.message, self.hardware_id, {
            "label": v.label.code if v.label else "", "confidence": f"{v.confidence:.4f}",
            "raw_label": v.raw_label.code if v.raw_label else "", "state": v.state.value,
            "ambiguous_with": ",".join(x.code for x in v.ambiguous_with), "latched": str(v.latched).lower(),
            "held_by": v.held_by})

    def statuses(self, now_ns: int) -> list[DiagnosticStatus]:
        elapsed = (now_ns - self._last_time_ns) / 1e9 if self._last_time_ns else 0.0
        self._last_time_ns = now_ns
        out = [self._stream_status(s, elapsed) for s in STREAMS]
        out += [self._buffers_status(), self._inference_status(), self._observability_status()]
        out += [self._joint_status(joint) for joint in self.pipeline.joints]
        return out

    def message(self, stamp_ns: int, now_ns: int) -> DiagnosticArray:
        msg = DiagnosticArray()
        msg.header.stamp = to_time(stamp_ns)
        msg.status = self.statuses(now_ns)
        return msg
