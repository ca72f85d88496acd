"""Replay of bags with gaps, damaged chunks and stamp jumps scores every hop it can, with bounded work.

Its verdicts are also the live monitor's, hop for hop.
"""

from __future__ import annotations

import dataclasses

import pytest
from model_fixtures import write_untrained_model
from replay_bags import copy_bag, restamp, stamp_of

from fault_monitor.bag import read_bag
from fault_monitor.generate_bags import SIM_EPOCH_NS, load_scenario, scenario_files, write_scenario_bag
from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.replay import ReplayOptions, replay_offline
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.ros.fault_label import status_values, verdict_status

MS = 1_000_000
SECONDS = 12.0
JOINT_TOPICS = ("/joint_states", "/joint_commands")
# An untrained model says something at every window when no confidence threshold holds it back:
# enough to count hops and compare verdicts, which is what these tests judge.
OPTIONS = ReplayOptions(confidence_threshold=0.0, timeline=False)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return load_model(write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt"))


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(next(p for p in scenario_files() if p.stem == "faults_a"))


@pytest.fixture(scope="module")
def intact(tmp_path_factory, scenario):
    """12 s of faults_a: both streams at 1 kHz, /fault_truth, the scenario's payload in the metadata."""
    return write_scenario_bag(scenario, tmp_path_factory.mktemp("bags") / "intact.mcap", duration_s=SECONDS).path


@pytest.fixture(scope="module")
def intact_result(intact, model):
    return replay_offline(intact, model, OPTIONS)


def joint_message_at(m, first_ns: int, last_ns: int) -> bool:
    return m.topic in JOINT_TOPICS and first_ns <= stamp_of(m.data) < last_ns


def test_a_20_ms_gap_costs_under_5_percent_of_the_scored_hops(tmp_path, intact, intact_result, model):
    start = SIM_EPOCH_NS + 6000 * MS
    gapped = copy_bag(intact, tmp_path / "gap.mcap", keep=lambda m: not joint_message_at(m, start, start + 20 * MS))
    report, score = replay_offline(gapped, model, OPTIONS)
    _, intact_score = intact_result
    assert intact_score.hops_scored > 150
    assert score.hops_scored >= 0.95 * intact_score.hops_scored
    assert report.hops["total"] == intact_result[0].hops["total"]       # nothing after the gap is dropped
    for stream in ("joint_states", "joint_commands"):
        counters = report.streams[stream]["counters"]
        assert (counters["gaps"], counters["dropped_samples"]) == (1, 20)
        assert sum(counters["rejected"].values()) == 0
    assert report.streams["joint_states"]["measured_rate_hz"] == 1000.0   # a hole is not a rate


def test_a_damaged_chunk_costs_that_chunk_only(tmp_path, intact, intact_result, model):
    data = bytearray(intact.read_bytes())
    middle = len(data) // 2
    data[middle: middle + 64] = bytes(64)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    report, score = replay_offline(damaged, model, OPTIONS)
    assert report.read["damage"]
    lost_s = 1.0 + model.window / 1000      # one 1 s chunk, then a window refilling
    assert score.hops_scored >= intact_result[1].hops_scored * (1 - (lost_s + 0.2) / SECONDS)
    assert report.hops["total"] >= intact_result[0].hops["total"] - (lost_s + 0.2) * 20


def test_a_600_s_forward_jump_is_one_new_time_base_not_12000_hops(tmp_path, intact, intact_result, model):
    jump_at, ahead = SIM_EPOCH_NS + 6000 * MS, 600 * 1_000_000_000

    def shift(m):
        if m.log_time_ns < jump_at:
            return m
        data = restamp(m.data, stamp_of(m.data) + ahead) if m.topic in JOINT_TOPICS else m.data
        return m._replace(data=data, log_time_ns=m.log_time_ns + ahead, publish_time_ns=m.publish_time_ns + ahead)

    jumped = copy_bag(intact, tmp_path / "jump.mcap", edit=shift)
    report, _ = replay_offline(jumped, model, OPTIONS)
    assert report.hops["total"] <= intact_result[0].hops["total"] + 2
    assert report.hops["classified"] >= intact_result[0].hops["classified"] - 2 * (model.window // 50 + 2)
    for stream in ("joint_states", "joint_commands"):
        assert report.streams[stream]["counters"]["jumps_forward"] == 1
    assert {e["kind"] for e in report.events} == {"jump_forward"}
    assert any("new time base 1 time(s)" in n for n in report.notes)
    assert report.seconds_of_data == pytest.approx(SECONDS, abs=0.01)   # the jump is not 600 s of data


def test_one_message_an_hour_ahead_is_dropped_and_counted(tmp_path, intact, intact_result, model):
    target = SIM_EPOCH_NS + 3000 * MS
    hour = 3600 * 1_000_000_000

    def poison(m):
        if m.topic == "/joint_states" and stamp_of(m.data) == target:
            return m._replace(data=restamp(m.data, target + hour))
        return m

    report, _ = replay_offline(copy_bag(intact, tmp_path / "future.mcap", edit=poison), model, OPTIONS)
    counters = report.streams["joint_states"]["counters"]
    assert counters["rejected"]["future_stamp"] == 1 and counters["jumps_forward"] == 0
    assert report.hops["total"] == intact_result[0].hops["total"]
    assert any("stamped far from their neighbours" in n for n in report.notes)


def test_replay_gives_the_verdicts_of_a_fresh_pipeline_fed_message_by_message(tmp_path, intact, scenario, model):
    """What replay writes on /fault_label is what the live monitor publishes for the same messages."""
    out = tmp_path / "o.mcap"
    replay_offline(intact, model, OPTIONS, out)
    written, _ = read_bag(out, topics=["/fault_label"])
    robot = build_robot_model(None, tuple(model.joint_names), RobotParameters(payload_kg=scenario.payload_kg))
    config = PipelineConfig(joints=tuple(model.joint_names), confidence_threshold=OPTIONS.confidence_threshold)
    live = MonitorPipeline(model, config, robot)
    messages, _ = read_bag(intact, topics=list(JOINT_TOPICS))
    hops = []
    for m in messages:
        hops += live.add(m.topic.lstrip("/"), m.data, 1).hops
    hops += live.flush().hops
    assert len(written) == len(hops) > 200

    def without_latency(values: dict) -> dict:
        return {k: v for k, v in values.items() if k != "latency_ms"}

    for message, (stamp, verdicts) in zip(written, hops):
        msg = message.decode()
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp
        got = [(s.name, s.message, without_latency(status_values(s))) for s in msg.status]
        want = [(v.joint, v.message, without_latency(status_values(verdict_status(v, "aubo_i3")))) for v in verdicts]
        assert got == want


def test_the_payload_comes_from_the_bags_metadata(intact_result, scenario):
    report, _ = intact_result
    assert report.payload == {"kg": scenario.payload_kg, "source": "bag metadata"}
    assert not any("payload" in n for n in report.notes)


def test_a_bag_without_payload_metadata_says_what_was_assumed(tmp_path, intact, model):
    bare = copy_bag(intact, tmp_path / "bare.mcap", keep=lambda m: m.log_time_ns < SIM_EPOCH_NS + 2000 * MS)
    report, _ = replay_offline(bare, model, OPTIONS)
    assert report.payload == {"kg": 0.0, "source": "assumed"}
    assert any("payload: 0 kg assumed" in n and "--payload KG" in n for n in report.notes)
    told, _ = replay_offline(bare, model, dataclasses.replace(OPTIONS, payload_kg=1.5))
    assert told.payload == {"kg": 1.5, "source": "--payload"}
