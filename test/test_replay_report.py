"""The replay report says what the monitor said (with or without truth) and what each stream is.

Outputs go where they are asked to, never into the bag's directory by default.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from conftest import REPO
from model_fixtures import write_untrained_model
from replay_bags import replay_in_process, write_bag

from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

N = 1500


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt")


@pytest.fixture(scope="module")
def streams():
    return ArmSimulator(SimConfig(seed=4)).run(2 * N)


@pytest.fixture
def run(capsys):
    return replay_in_process(capsys)


def replay_json(run, bag, model_path, out, *extra):
    code, stdout, stderr = run(bag, "--model", model_path, "--out", out, "--confidence-threshold", "0", *extra)
    assert code == 0, stderr
    return json.loads(out.with_suffix(".report.json").read_text()), stdout


def test_without_truth_the_labels_are_reported_not_scored(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "plain.mcap", streams, n=N)
    report, stdout = replay_json(run, bag, model_path, tmp_path / "o.mcap")
    assert "no /fault_truth: labels reported, not scored" in stdout
    assert "nan" not in stdout and "accuracy" not in stdout and "detected 0/0" not in stdout
    assert report["score"] is None and report["truth"]["present"] is False
    changes = report["labels"]["changes"]
    assert list(changes) == list(JOINT_NAMES)
    for entries in changes.values():
        assert entries and {"t_s", "label", "confidence", "level", "ambiguous_with", "latched"} <= set(entries[0])
        assert any(e["label"] for e in entries)   # a label, not only "insufficient data"
    first = changes["shoulder_joint"][0]
    assert f"{first['t_s']:9.3f} s" in stdout and "what the monitor said" in stdout
    md = (tmp_path / "o.report.md").read_text()
    assert all(f"{e['t_s']:9.3f} s  {e['label'] or '-':4s} {e['level']:5s}" in md for e in changes["wrist3_joint"])
    assert (tmp_path / "o.timeline.png").stat().st_size > 10_000   # the picture, without truth too


def test_with_truth_the_labels_are_scored_and_listed(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "truth.mcap", streams, n=2 * N, truth=True)   # scored 1.5 s after the truth began
    report, stdout = replay_json(run, bag, model_path, tmp_path / "o.mcap")
    assert report["truth"] == {"present": True, "messages": 3, "undecodable": 0}
    assert report["score"]["hops_scored"] > 0 and "label accuracy" in stdout
    assert "what the monitor said" in stdout and "no /fault_truth" not in stdout


def test_a_224_hz_stream_is_named_by_its_rate_not_as_gaps(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "slow.mcap", streams, n=N, period_ns=round(1e9 / 224))
    report, stdout = replay_json(run, bag, model_path, tmp_path / "o.mcap")
    states = report["streams"]["joint_states"]
    assert states["measured_rate_hz"] == pytest.approx(224, abs=0.5) and states["rate_matches_model"] is False
    assert "224 Hz measured from stamps, model 1000 Hz (NOT the model's)" in stdout
    assert any("runs at 224 Hz" in n and "does not resample" in n for n in report["notes"])
    assert "gaps" not in stdout
    assert report["windows"]["classified"] == 0


def test_zero_effort_and_foreign_joints_are_said_plainly(tmp_path, streams, model_path, run):
    names = (*JOINT_NAMES, "gripper_joint")
    wide = {k: np.hstack([streams[k][:N], np.zeros((N, 1))])
            for k in ("q_sensor", "v_sensor", "tau_meas", "q_ref", "qd_ref", "tau_cmd")}
    bag = write_bag(tmp_path / "odd.mcap", wide, n=N, names=names, effort_scale=0.0)
    report, stdout = replay_json(run, bag, model_path, tmp_path / "o.mcap")
    notes = "\n".join(report["notes"])
    assert "/joint_states: effort is zero in every message: the measured torque is missing" in notes
    assert "carries joints the model does not know: gripper_joint (ignored)" in notes
    assert "messages carry 7 joint(s); the model has 6" in notes
    assert report["streams"]["joint_states"]["effort_all_zero"] is True
    assert report["streams"]["joint_commands"]["effort_all_zero"] is False
    assert "effort all zero" in stdout


def test_missing_monitored_joints_are_named(tmp_path, streams, model_path, run):
    five = {k: streams[k][:N, :5] for k in ("q_sensor", "v_sensor", "tau_meas", "q_ref", "qd_ref", "tau_cmd")}
    bag = write_bag(tmp_path / "five.mcap", five, n=N, names=JOINT_NAMES[:5])
    report, _ = replay_json(run, bag, model_path, tmp_path / "o.mcap")
    assert any("lacks monitored joint(s) wrist3_joint" in n for n in report["notes"])
    assert report["windows"]["classified"] == 0


def test_out_through_a_file_is_a_clear_error(tmp_path, streams, model_path, run):
    bag = write_bag(tmp_path / "b.mcap", streams, n=300)
    (tmp_path / "afile").write_text("I am a file")
    code, _, stderr = run(bag, "--model", model_path, "--out", tmp_path / "afile" / "x.mcap")
    assert code == 1 and "afile is a file, not a directory" in stderr and "Traceback" not in stderr
    (tmp_path / "adir.mcap").mkdir()
    code, _, stderr = run(bag, "--model", model_path, "--out", tmp_path / "adir.mcap")
    assert code == 1 and "a directory" in stderr


def test_default_outputs_go_to_replay_out_not_beside_the_bag(tmp_path, streams, model_path, run, monkeypatch):
    bags = tmp_path / "bags"
    bags.mkdir()
    bag = write_bag(bags / "b.mcap", streams, n=300)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    code, stdout, stderr = run(bag, "--model", model_path)
    assert code == 0, stderr
    assert sorted(p.name for p in bags.iterdir()) == ["b.mcap"]
    assert sorted(p.name for p in (work / "replay_out").iterdir()) == [
        "b.replay.mcap", "b.replay.report.json", "b.replay.report.md", "b.replay.timeline.png"]
    assert "wrote replay_out/b.replay.mcap" in stdout


def test_the_default_output_directory_is_ignored_by_git():
    ignored = subprocess.run(["git", "check-ignore", "-q", "replay_out/faults_a.replay.mcap"], cwd=REPO)
    assert ignored.returncode == 0, "replay_out/ must be git-ignored: README's `replay bags/faults_a.mcap` writes there"
