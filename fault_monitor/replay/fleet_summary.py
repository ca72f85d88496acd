"""The fleet summary: per bag and per fault class, detections, delays and false alarms.

Built from the per-bag summaries that fleet tasks return (plain dicts, so they travel from
Ray workers or child processes), written as fleet.json and fleet.md in the output
directory and printed. A bag that failed is listed with its error and counts nowhere else.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from fault_monitor.labels import FAULTS
from fault_monitor.replay.report import ReplayReport
from fault_monitor.scoring import ScoreReport


def bag_summary(bag: str, report: ReplayReport, score: ScoreReport | None, base: Path | None) -> dict:
    """Return what the fleet keeps of one replay."""
    out = {"bag": bag, "ok": True, "error": "", "report": f"{base}.report.md" if base else "",
           "seconds_of_data": round(report.seconds_of_data, 3), "wall_s": round(report.wall_s, 3),
           "hops": report.hops["total"], "truth": score is not None, "notes": len(report.notes),
           "label_changes": sum(len(v) for v in report.labels["changes"].values())}
    if score is not None:
        out |= {"faults": len(score.events), "detected": sum(e.detected for e in score.events),
                "false_alarms": len(score.false_alarms), "accuracy": score.accuracy if score.hops_scored else None,
                "events": [{"joint": e.joint, "label": e.label, "detected": e.detected, "delay_ms": e.delay_ms}
                           for e in score.events],
                "false_alarm_labels": [fa.predicted for fa in score.false_alarms]}
    return out


def failed_summary(bag: str, error: str) -> dict:
    return {"bag": bag, "ok": False, "error": error}


def per_class(bags: list[dict]) -> dict[str, dict]:
    out = {}
    scored = [b for b in bags if b.get("ok") and b.get("truth")]
    for label in FAULTS:
        events = [e for b in scored for e in b["events"] if e["label"] == label.code]
        delays = [e["delay_ms"] for e in events if e["detected"]]
        out[label.code] = {"faults": len(events), "detected": len(delays),
                           "median_delay_ms": statistics.median(delays) if delays else None,
                           "max_delay_ms": max(delays) if delays else None,
                           "false_alarms": sum(b["false_alarm_labels"].count(label.code) for b in scored)}
    return out


def fleet_text(bags: list[dict], backend: str, wall_s: float) -> str:
    ok = [b for b in bags if b["ok"]]
    data_s = sum(b["seconds_of_data"] for b in ok)
    lines = [f"fleet: {len(bags)} bag(s), {len(ok)} replayed, {len(bags) - len(ok)} failed; {data_s:.1f} s of data "
             f"in {wall_s:.1f} s ({data_s / wall_s if wall_s > 0 else float('nan'):.1f}x real time) on {backend}",
             "", f"{'bag':32s} {'faults':>7s} {'detected':>9s} {'false al.':>9s} {'accuracy':>9s}  report"]
    for b in bags:
        if not b["ok"]:
            lines.append(f"{Path(b['bag']).name:32s} FAILED: {b['error']}")
        elif not b["truth"]:
            lines.append(f"{Path(b['bag']).name:32s} {'-':>7s} {'-':>9s} {'-':>9s} {'-':>9s}  {b['report']} "
                         f"(no /fault_truth: {b['label_changes']} label changes reported, not scored)")
        else:
            accuracy = f"{100 * b['accuracy']:.1f} %" if b["accuracy"] is not None else "-"
            lines.append(f"{Path(b['bag']).name:32s} {b['faults']:7d} {b['detected']:9d} {b['false_alarms']:9d} "
                         f"{accuracy:>9s}  {b['report']}")
    classes = per_class(bags)
    if any(c["faults"] or c["false_alarms"] for c in classes.values()):
        lines += ["", f"{'class':6s} {'faults':>7s} {'detected':>9s} {'median delay ms':>16s} {'max delay ms':>13s} "
                      f"{'false alarms':>13s}"]
        for code, c in classes.items():
            median = f"{c['median_delay_ms']:.0f}" if c["median_delay_ms"] is not None else "-"
            worst = f"{c['max_delay_ms']:.0f}" if c["max_delay_ms"] is not None else "-"
            lines.append(f"{code:6s} {c['faults']:7d} {c['detected']:9d} {median:>16s} {worst:>13s} "
                         f"{c['false_alarms']:13d}")
    return "\n".join(lines)


def write_fleet(bags: list[dict], backend: str, wall_s: float, directory: Path) -> list[Path]:
    text = fleet_text(bags, backend, wall_s)
    json_path, md_path = directory / "fleet.json", directory / "fleet.md"
    json_path.write_text(json.dumps({"backend": backend, "wall_s": wall_s, "bags": bags,
                                     "per_class": per_class(bags)}, indent=1) + "\n")
    md_path.write_text("```\n" + text + "\n```\n")
    return [json_path, md_path]
