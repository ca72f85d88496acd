"""Fleet replay: several bags as Ray tasks (or local processes), one report each and a fleet summary.

A bag that fails fails alone; Ray missing or a cluster unreachable falls back to local processes.
"""

from __future__ import annotations

import json
import socket
import sys

import pytest
from model_fixtures import write_untrained_model
from replay_bags import replay_in_process

from fault_monitor.generate_bags import load_scenario, scenario_files, write_scenario_bag
from fault_monitor.replay.options import UsageError
from fault_monitor.replay.outputs import expand_bags, output_stems

SECONDS = 2.0


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt")


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    """Two scenario bags and one file that is no bag at all."""
    directory = tmp_path_factory.mktemp("fleet")
    for path in scenario_files():
        if path.stem in ("faults_a", "healthy_soak"):
            write_scenario_bag(load_scenario(path), directory / f"{path.stem}.mcap", duration_s=SECONDS)
    (directory / "broken.mcap").write_bytes(b"not a bag at all")
    return directory


@pytest.fixture
def run(capsys):
    return replay_in_process(capsys)


def check_fleet_outputs(out, stdout) -> dict:
    summary = json.loads((out / "fleet.json").read_text())
    by_bag = {b["bag"].rsplit("/", 1)[-1]: b for b in summary["bags"]}
    assert not by_bag["broken.mcap"]["ok"] and "not an MCAP file" in by_bag["broken.mcap"]["error"]
    for name in ("faults_a", "healthy_soak"):
        assert by_bag[f"{name}.mcap"]["ok"], by_bag[f"{name}.mcap"]
        report = json.loads((out / f"{name}.replay.report.json").read_text())
        assert report["hops"]["total"] == by_bag[f"{name}.mcap"]["hops"] > 0
    assert by_bag["faults_a.mcap"]["faults"] == 2 and by_bag["healthy_soak.mcap"]["faults"] == 0
    assert set(summary["per_class"]) == {f"F{i}" for i in range(1, 10)}
    assert summary["per_class"]["F1"]["faults"] == 1    # faults_a: F1 on shoulder_joint at 1.5 s
    assert "fleet: 3 bag(s), 2 replayed, 1 failed" in stdout and "FAILED" in stdout
    assert (out / "fleet.md").read_text().count(".mcap") >= 3
    return summary


def test_a_fleet_runs_on_ray_and_a_bad_bag_fails_alone(tmp_path, fleet_dir, model_path, run):
    pytest.importorskip("ray")
    code, stdout, stderr = run(fleet_dir, "--model", model_path, "--out", tmp_path, "--workers", "2", "--no-output")
    assert code == 1, stderr                         # one bag failed: the exit says so ...
    summary = check_fleet_outputs(tmp_path, stdout)   # ... and the others are reported all the same
    assert summary["backend"] == "Ray (local, 2 worker(s))"
    assert not list(tmp_path.glob("*.replay.mcap"))   # --no-output: reports only


def test_without_ray_the_fleet_runs_on_local_processes(tmp_path, fleet_dir, model_path, run, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)    # how Python says "not installed": import raises ImportError
    bags = sorted(fleet_dir.glob("*.mcap"))
    code, stdout, stderr = run(*bags, "--model", model_path, "--out", tmp_path, "--workers", "2")
    assert code == 1
    assert "Ray is not installed" in stderr and "running the fleet on 2 local process(es) instead" in stderr
    summary = check_fleet_outputs(tmp_path, stdout)
    assert summary["backend"] == "2 local process(es)"
    assert (tmp_path / "faults_a.replay.mcap").is_file()


def test_an_unreachable_cluster_falls_back_to_local_processes(tmp_path, fleet_dir, model_path, run):
    with socket.socket() as probe:   # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    bags = [fleet_dir / "healthy_soak.mcap", fleet_dir / "faults_a.mcap"]
    code, stdout, stderr = run(*bags, "--model", model_path, "--out", tmp_path, "--workers", "1",
                               "--address", f"127.0.0.1:{port}", "--no-output")
    assert code == 0, stderr
    assert f"the Ray cluster at 127.0.0.1:{port} does not answer" in stderr and "local process" in stderr
    assert json.loads((tmp_path / "fleet.json").read_text())["backend"] == "1 local process(es)"


def test_fleet_arguments_are_checked(tmp_path, fleet_dir, model_path, run):
    code, _, stderr = run(fleet_dir, "--model", model_path, "--out", tmp_path / "x.mcap")
    assert code == 1 and "several bags need an output directory" in stderr
    code, _, stderr = run(fleet_dir, "--live")
    assert code == 1 and "--live plays one bag" in stderr
    (tmp_path / "empty").mkdir()
    code, _, stderr = run(tmp_path / "empty", "--model", model_path)
    assert code == 1 and "a directory with no bags in it" in stderr


def test_a_rosbag2_directory_is_one_bag_and_names_stay_unique(tmp_path):
    rosbag2 = tmp_path / "run_2024"
    rosbag2.mkdir()
    (rosbag2 / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (rosbag2 / "run_2024_0.mcap").write_bytes(b"")
    assert expand_bags([rosbag2]) == ([rosbag2], False)
    (tmp_path / "a.mcap").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("not a bag")
    bags, fleet = expand_bags([tmp_path])
    assert fleet and bags == [tmp_path / "a.mcap", rosbag2]
    assert output_stems([tmp_path / "a.mcap", tmp_path / "x" / "a.mcap", rosbag2]) == ["a", "a-2", "run_2024"]
    with pytest.raises(UsageError, match="no such file"):
        expand_bags([tmp_path / "missing.mcap"])


def test_a_single_bag_replay_never_imports_ray(tmp_path, fleet_dir, model_path):
    import subprocess

    code = ("import sys; from fault_monitor.replay import main; "
            f"code = main([{str(fleet_dir / 'healthy_soak.mcap')!r}, '--model', {str(model_path)!r}, '--no-output']); "
            "print('RAY' if 'ray' in sys.modules else 'NO RAY', code)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.stdout.strip().endswith("NO RAY 0"), result.stderr
