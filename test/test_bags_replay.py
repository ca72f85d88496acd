"""Every shipped bag replayed through the monitor's pipeline with the shipped model.

The labels match /fault_truth as recorded in bags/expected.json (tools/bag_expectations.py, which
regenerates it from whatever model is shipped).

Tolerances (the replay itself is deterministic; they cover numerical differences between
machines and inference back ends, which can move a borderline window by one hop):
  - a fault recorded as detected stays detected, at most DELAY_TOLERANCE_MS later;
  - accuracy at most ACCURACY_TOLERANCE lower;
  - at most FALSE_ALARM_TOLERANCE more false alarms (none on the healthy soak).
"""

import json

import pytest

from conftest import REPO, load_script

from fault_monitor.model_io import describe_operating_point, load_model
from fault_monitor.replay import ReplayOptions, replay_offline

EXPECTED = json.loads((REPO / "bags" / "expected.json").read_text())
DELAY_TOLERANCE_MS = 250      # five hops
ACCURACY_TOLERANCE = 0.02
FALSE_ALARM_TOLERANCE = 1
REGENERATE = "rerun `.venv/bin/python tools/bag_expectations.py`"


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.mark.parametrize("bag", sorted(EXPECTED))
def test_bag_replays_as_expected(bag, model):
    expected = EXPECTED[bag]
    assert expected["model_id"] == model.model_id, f"bags/expected.json is for {expected['model_id']}, the " \
        f"shipped model is {model.model_id}: {REGENERATE}"
    point = describe_operating_point(model.meta.get("operating_point"))
    assert expected.get("operating_point") == point, f"bags/expected.json is for the operating point " \
        f"{expected.get('operating_point')}, the shipped model's is {point}: {REGENERATE}"
    report, score = replay_offline(REPO / "bags" / bag, model, ReplayOptions(timeline=False))
    assert report.read["complete"] and not report.read["damage"]
    assert report.payload["kg"] == expected["payload_kg"], f"{bag}: payload changed: {REGENERATE}"
    assert report.hops["total"] == expected["hops"]
    assert [(e.joint, e.label) for e in score.events] == [(e["joint"], e["label"]) for e in expected["events"]]
    for got, want in zip(score.events, expected["events"]):
        if want["detected"]:
            assert got.detected, f"{bag}: {want['label']} on {want['joint']} at {want['onset_s']} s no longer detected"
            assert got.delay_ms <= want["delay_ms"] + DELAY_TOLERANCE_MS, (bag, want)
    if expected["accuracy"] is not None:
        assert score.accuracy >= expected["accuracy"] - ACCURACY_TOLERANCE
    tolerance = 0 if bag == "healthy_soak.mcap" else FALSE_ALARM_TOLERANCE
    assert len(score.false_alarms) <= expected["false_alarms"] + tolerance


def test_the_healthy_soak_raises_no_alarm():
    assert EXPECTED["healthy_soak.mcap"]["false_alarms"] == 0
    assert EXPECTED["healthy_soak.mcap"]["accuracy"] >= 0.99


def test_bag_expectations_refuses_a_model_it_cannot_read_before_writing(tmp_path, capsys):
    tool = load_script(REPO / "tools" / "bag_expectations.py")
    out = tmp_path / "expected.json"
    with pytest.raises(SystemExit) as exit_info:
        tool.main(["--model", str(tmp_path / "none.pt"), "--out", str(out)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--model" in err and "none.pt: model file not found" in err, err
    assert not out.exists() and "Traceback" not in err
