"""The monitor's /diagnostics content, diagnostic_updater style, built from pipeline counters.

A plain task class (like diagnostic_common_diagnostics' CpuTask): the node calls
`record` after each /fault_label and `message` from its 1 Hz timer; tests call both
without spinning. Status names are "<node>: <task>", hardware_id the robot name.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from fault_monitor.ros.stamps import level_byte, to_time
from fault_monitor.pipeline import STREAMS, MonitorPipeline
from fault_monitor.verdict import JointVerdict, Level

NOMINAL_RATE_HZ = 1000.0


def _status(level: Level, name: str, message: str, hardware_id: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level_byte(level), name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


class DiagnosticsTask:
    def __init__(self, node_name: str, hardware_id: str, pipeline: MonitorPipeline) -> None:
        self.node_name = node_name
        self.hardware_id = hardware_id
        self.pipeline = pipeline
        self.latest: dict[str, JointVerdict] = {}
        self.label_latency_ms: deque[float] = deque(maxlen=2000)
        self.labels_published = 0
        self._last_counts = {s: (0, 0.0) for s in STREAMS}
        self._last_time_ns = 0
        self._last_problems = {s: 0 for s in STREAMS}

    def record(self, verdicts: list[JointVerdict]) -> None:
        self.labels_published += 1
        for v in verdicts:
            self.latest[v.joint] = v
        if verdicts and np.isfinite(verdicts[0].latency_ms):
            self.label_latency_ms.append(verdicts[0].latency_ms)

    def _stream_status(self, stream: str, elapsed_s: float) -> DiagnosticStatus:
        c = self.pipeline.counters[stream]
        previous = self._last_counts[stream][0]
        rate = (c.messages - previous) / elapsed_s if elapsed_s > 0 else 0.0
        self._last_counts[stream] = (c.messages, rate)
        rejected = sum(c.rejected.values())
        problems = rejected + c.gaps + c.out_of_order
        new_problems = problems - self._last_problems[stream]
        self._last_problems[stream] = problems
        if c.messages == 0 or rate == 0.0:
            level, message = Level.STALE if stream == "joint_states" else Level.WARN, "no messages"
            if stream == "joint_commands":
                message = "no reference: no messages (no fault claims)"
        elif new_problems:
            level, message = Level.WARN, f"{new_problems} input problem(s) in the last period"
        elif rate < 0.9 * NOMINAL_RATE_HZ:
            level, message = Level.WARN, f"rate {rate:.0f} Hz below the {NOMINAL_RATE_HZ:.0f} Hz the model expects"
        else:
            level, message = Level.OK, f"{rate:.0f} Hz"
        values = {"rate_hz": f"{rate:.1f}", "messages": c.messages, "samples": c.samples, "gaps": c.gaps,
                  "dropped_samples": c.dropped_samples, "out_of_order": c.out_of_order,
                  "unknown_joint_messages": c.unknown_joint_messages,
                  "missing_joint_messages": c.missing_joint_messages}
        values |= {f"rejected_{reason}": n for reason, n in c.rejected.items()}
        return _status(level, f"{self.node_name}: input {stream}", message, self.hardware_id, values)

    def statuses(self, now_ns: int) -> list[DiagnosticStatus]:
        elapsed = (now_ns - self._last_time_ns) / 1e9 if self._last_time_ns else 0.0
        self._last_time_ns = now_ns
        p = self.pipeline
        out = [self._stream_status(s, elapsed) for s in STREAMS]
        fill = p.buffer_fill()
        full = min(fill) >= 1.0
        out.append(_status(Level.OK if full else Level.WARN, f"{self.node_name}: buffers",
                           "all windows complete" if full else "some windows incomplete (start-up or gap)",
                           self.hardware_id,
                           {f"fill_{j}": f"{f:.3f}" for j, f in zip(p.joints, fill)} |
                           {"window": p.window, "time_resets": p.time_resets,
                            "windows_classified": p.windows_classified,
                            "windows_incomplete": p.windows_incomplete}))
        inf50, inf99 = p.inference_percentiles()
        lat = list(self.label_latency_ms)
        lat50, lat99 = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99))) if lat else (np.nan, np.nan)
        out.append(_status(Level.OK, f"{self.node_name}: inference", f"{p.model.model_id}", self.hardware_id, {
            "model_id": p.model.model_id, "model_path": str(p.model.path), "window": p.window,
            "hop_ms": p.config.hop, "debounce": p.config.debounce,
            "inference_ms_p50": f"{inf50:.3f}", "inference_ms_p99": f"{inf99:.3f}",
            "latency_ms_p50": f"{lat50:.3f}", "latency_ms_p99": f"{lat99:.3f}",
            "labels_published": self.labels_published}))
        for joint in p.joints:
            v = self.latest.get(joint)
            if v is None:
                out.append(_status(Level.STALE, f"{self.node_name}: joint {joint}", "no verdict yet",
                                   self.hardware_id, {}))
                continue
            out.append(_status(v.level, f"{self.node_name}: joint {joint}", v.message, self.hardware_id, {
                "label": v.label.code if v.label else "", "confidence": f"{v.confidence:.4f}",
                "raw_label": v.raw_label.code if v.raw_label else "", "state": v.state.value}))
        return out

    def message(self, stamp_ns: int, now_ns: int) -> DiagnosticArray:
        msg = DiagnosticArray()
        msg.header.stamp = to_time(stamp_ns)
        msg.status = self.statuses(now_ns)
        return msg
