"""Every shipped bag replayed through the monitor's pipeline with the shipped model: the labels
match /fault_truth as recorded in bags/expected.json (tools/bag_expectations.py)."""

import json

import pytest

from conftest import REPO

from fault_monitor.model_io import load_model
from fault_monitor.pipeline import PipelineConfig
from fault_monitor.replay import replay_offline

EXPECTED = json.loads((REPO / "bags" / "expected.json").read_text())
DELAY_TOLERANCE_MS = 250      # one debounce hop of slack per fault
ACCURACY_TOLERANCE = 0.02


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.mark.parametrize("bag", sorted(EXPECTED))
def test_bag_replays_as_expected(bag, model):
    expected = EXPECTED[bag]
    assert expected["model_id"] == model.model_id, "bags/expected.json is for another model: rerun tools/bag_expectations.py"
    config = PipelineConfig(joints=tuple(model.meta["joint_names"]), threads=2)
    report, score = replay_offline(REPO / "bags" / bag, None, model, config, {}, {}, timeline=False)
    assert report.read["complete"] and not report.read["damage"]
    assert len(score.events) == len(expected["events"])
    for got, want in zip(score.events, expected["events"]):
        assert (got.joint, got.label) == (want["joint"], want["label"])
        if want["detected"]:
            assert got.detected, f"{bag}: {want['label']} on {want['joint']} at {want['onset_s']} s no longer detected"
            assert got.delay_ms <= want["delay_ms"] + DELAY_TOLERANCE_MS
    assert score.accuracy >= expected["accuracy"] - ACCURACY_TOLERANCE
    assert len(score.false_alarms) <= expected["false_alarms"]


def test_the_healthy_soak_raises_no_alarm(model):
    assert EXPECTED["healthy_soak.mcap"]["false_alarms"] == 0
    assert EXPECTED["healthy_soak.mcap"]["accuracy"] >= 0.99
