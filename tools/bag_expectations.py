"""Replay every shipped bag with the shipped model and write bags/expected.json.

    .venv/bin/python tools/bag_expectations.py [--model other.pt --out other.json]

Whatever model is shipped (models/dcnn.pt): its id, input and window are recorded with the
figures, and test/test_bags_replay.py replays the bags in CI and fails when the monitor
does worse than recorded here, beyond the tolerances stated in that test (a detected fault
missed or detected later, accuracy lower, more false alarms) — or when the shipped model is
not the one recorded, with the command to rerun. Rerun after retraining the model or
regenerating the bags. The replay is replay's own (`replay_offline`, default options, one
torch thread; the payload from each bag's metadata), so the expectations are what a user
of `replay bags/<bag>` sees.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fault_monitor.model_io import LoadedModel, describe_operating_point, load_model_or_refuse
from fault_monitor.replay import ReplayOptions, replay_offline
from fault_monitor.resources import SOURCE_ROOT as REPO

OPTIONS = ReplayOptions(timeline=False)


def expectations(path: Path, model: LoadedModel) -> dict:
    """Return what replaying `path` gives, in the form bags/expected.json keeps."""
    report, score = replay_offline(path, model, OPTIONS)
    if score is None:
        raise SystemExit(f"{path}: no /fault_truth: a shipped bag must carry its truth")
    return {"model_id": model.model_id, "operating_point": describe_operating_point(model.meta.get("operating_point")),
            "model_input": model.spec.kind, "window": model.window,
            "payload_kg": report.payload["kg"], "hops": report.hops["total"],
            "accuracy": round(score.accuracy, 4) if score.hops_scored else None,
            "false_alarms": len(score.false_alarms),
            "events": [{"joint": e.joint, "label": e.label, "onset_s": round((e.onset_ns - score.origin_ns) / 1e9, 3),
                        "detected": e.detected, "delay_ms": e.delay_ms, "first_label": e.first_label}
                       for e in score.events]}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="another model (default: the shipped one)")
    parser.add_argument("--out", type=Path, default=REPO / "bags" / "expected.json",
                        help="where to write (default bags/expected.json, what test_bags_replay checks)")
    args = parser.parse_args(argv)
    model = load_model_or_refuse(parser, args.model)
    out = {p.name: expectations(p, model) for p in sorted((REPO / "bags").glob("*.mcap"))}
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    for name, r in out.items():
        detected = sum(e["detected"] for e in r["events"])
        accuracy = f"{100 * r['accuracy']:.1f} %" if r["accuracy"] is not None else "-"
        print(f"{name}: {detected}/{len(r['events'])} faults detected, accuracy {accuracy}, "
              f"false alarms {r['false_alarms']} ({r['model_id']}, payload {r['payload_kg']:g} kg)")


if __name__ == "__main__":
    main()
