"""Replay every shipped bag with the shipped model and write bags/expected.json.

    .venv/bin/python tools/bag_expectations.py
test/test_bags_replay.py replays the bags in CI and fails when the monitor does worse than
recorded here: a fault it detected is missed or detected later than the tolerance, accuracy
drops, or false alarms appear. Rerun after retraining the model or regenerating the bags.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fault_monitor.model_io import load_model  # noqa: E402
from fault_monitor.pipeline import PipelineConfig  # noqa: E402
from fault_monitor.replay import replay_offline  # noqa: E402


def replay_bag(path: Path, model) -> dict:
    config = PipelineConfig(joints=tuple(model.meta["joint_names"]), threads=2)
    _, score = replay_offline(path, None, model, config, {}, {}, timeline=False)
    return {"model_id": model.model_id, "accuracy": round(score.accuracy, 4),
            "false_alarms": len(score.false_alarms),
            "events": [{"joint": e.joint, "label": e.label, "onset_s": round((e.onset_ns - score.origin_ns) / 1e9, 3),
                        "detected": e.detected, "delay_ms": e.delay_ms, "first_label": e.first_label}
                       for e in score.events]}


def main() -> None:
    model = load_model()
    out = {p.name: replay_bag(p, model) for p in sorted((REPO / "bags").glob("*.mcap"))}
    (REPO / "bags" / "expected.json").write_text(json.dumps(out, indent=2) + "\n")
    for name, r in out.items():
        detected = sum(e["detected"] for e in r["events"])
        print(f"{name}: {detected}/{len(r['events'])} faults detected, accuracy {100 * r['accuracy']:.1f} %, "
              f"false alarms {r['false_alarms']}")


if __name__ == "__main__":
    main()
