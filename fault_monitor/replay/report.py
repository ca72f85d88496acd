"""The replay report: what was read, what each stream is, what the monitor said, and how well (with truth).

One `ReplayReport` per bag, written as <base>.report.json (everything) and <base>.report.md
(the console text with every label change); the console shows the same text with at most
CONSOLE_CHANGES changes per joint. A bag without /fault_truth is reported, not scored: no
accuracy line, and the label timeline is the result.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from fault_monitor.bag import ReadReport
from fault_monitor.pipeline import STREAMS
from fault_monitor.replay.timeline import change_text
from fault_monitor.scoring import ScoreReport

CONSOLE_CHANGES = 8
NO_TRUTH = "no /fault_truth: labels reported, not scored"


@dataclass
class ReplayReport:
    bag: str
    model: dict
    payload: dict
    read: dict
    streams: dict                       # stream -> profile (inputs.StreamProfile) + pipeline counters
    events: list[dict]                  # time-base restarts and jumps (the first MAX_EVENTS)
    hops: dict
    windows: dict
    truth: dict
    labels: dict                        # timeline.LabelChanges.to_dict()
    score: dict | None
    notes: list[str] = field(default_factory=list)
    seconds_of_data: float = 0.0
    wall_s: float = 0.0

    @property
    def speed(self) -> float:
        return self.seconds_of_data / self.wall_s if self.wall_s > 0 else math.nan

    @property
    def has_truth(self) -> bool:
        return self.score is not None

    def to_dict(self) -> dict:
        return asdict(self) | {"speed_x_realtime": self.speed}


def read_dict(rr: ReadReport) -> dict:
    return {"complete": rr.complete, "storage": rr.storage, "messages": dict(rr.messages),
            "skipped": dict(rr.skipped), "lost": dict(rr.lost), "bytes_lost": rr.bytes_lost,
            "non_monotonic_log_times": rr.non_monotonic,
            "damage": [{"offset": d.offset, "length": d.length, "what": d.what} for d in rr.damage],
            "warnings": list(rr.warnings), "error": rr.error}


def _read_lines(read: dict) -> list[str]:
    msgs = sum(read["messages"].values())
    state = "complete" if read["complete"] else "INCOMPLETE"
    lines = [f"read {msgs} messages, bag {state}" + (f", {read['bytes_lost']} bytes lost" if read["bytes_lost"]
                                                     else "")]
    lines += [f"  damage at byte {d['offset']}: {d['what']} ({d['length']} bytes)" for d in read["damage"]]
    lines += [f"  lost {n} messages of {topic}" for topic, n in read["lost"].items() if n]
    lines += [f"  skipped {n} messages of {topic} (schema not decodable here)" for topic, n in read["skipped"].items()
              if n]
    if read["non_monotonic_log_times"]:
        lines.append(f"  {read['non_monotonic_log_times']} messages with log times running backwards")
    return lines


def _stream_lines(stream: str, s: dict) -> list[str]:
    if not s.get("messages"):
        return [f"{stream}: none"]
    rate = f"{s['measured_rate_hz']:.0f} Hz" if s["measured_rate_hz"] else "rate unknown"
    verdict = "as the model" if s["rate_matches_model"] else "NOT the model's"
    joints = "/".join(map(str, s["joint_counts"])) or "?"
    lines = [f"{stream} ({s['topic']}): {s['messages']} messages, {rate} measured from stamps, model "
             f"{s['model_rate_hz']:.0f} Hz ({verdict}); {joints} joints; effort "
             + ("all zero" if s["effort_all_zero"] else "present" if s["effort_messages"] else "absent")]
    c = s["counters"]
    # Off the model's rate every sample is a "gap" on the 1 ms grid: the rate (and its note) says it instead.
    counted = ("gaps", "dropped_samples") if s["rate_matches_model"] is not False else ()
    problems = [f"{k.replace('_', ' ')} {c[k]}" for k in (*counted, "out_of_order", "restarts", "jumps_forward")
                if c.get(k)]
    problems += [f"rejected {k} {v}" for k, v in c["rejected"].items() if v]
    if problems:
        lines.append("  " + ", ".join(problems))
    return lines


def _label_lines(labels: dict, limit: int | None) -> list[str]:
    lines = ["what the monitor said (label changes per joint; t from the first /joint_states stamp):"]
    for joint, entries in labels["changes"].items():
        lines.append(f"  {joint}: {len(entries)} change(s)")
        shown = entries if limit is None else entries[:limit]
        lines += [f"    {change_text(e)}" for e in shown]
        if len(shown) < len(entries):
            lines.append(f"    ... {len(entries) - len(shown)} more in the report (.report.md/.json)")
        if labels["dropped"].get(joint):
            lines.append(f"    ({labels['dropped'][joint]} further changes not kept)")
    return lines


def report_text(report: ReplayReport, score: ScoreReport | None, changes_limit: int | None = CONSOLE_CHANGES) -> str:
    lines = [f"replay of {report.bag}: {report.seconds_of_data:.1f} s of data in {report.wall_s:.1f} s "
             f"({report.speed:.1f}x real time); model {report.model['id']} ({report.model['input']} input), "
             f"payload {report.payload['kg']:g} kg ({report.payload['source']})"]
    lines += _read_lines(report.read)
    for stream in STREAMS:
        lines += _stream_lines(stream, report.streams[stream])
    lines.append(f"hops {report.hops['total']} ({report.hops['classified']} with a classified window); windows "
                 f"classified {report.windows['classified']}, incomplete {report.windows['incomplete']}, "
                 f"sensor-side only {report.windows['sensor_only']}")
    lines += [f"note: {n}" for n in report.notes]
    lines.append("")
    lines += _label_lines(report.labels, changes_limit)
    lines.append("")
    lines.append(score.text() if score is not None else NO_TRUTH)
    return "\n".join(lines)


def write_report(report: ReplayReport, score: ScoreReport | None, base: Path) -> list[Path]:
    """<base>.report.json and <base>.report.md; returns the paths."""
    json_path, md_path = Path(f"{base}.report.json"), Path(f"{base}.report.md")
    json_path.write_text(json.dumps(report.to_dict(), indent=1, default=str) + "\n")
    md_path.write_text("```\n" + report_text(report, score, changes_limit=None) + "\n```\n")
    return [json_path, md_path]
