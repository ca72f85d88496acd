"""Plant-versus-model mismatch: the plant differs, the controller keeps the nominal model."""

import json

import numpy as np
import pytest

from conftest import REPO, load_script

from sim_joint.faults import nominal_fault
from sim_joint.mismatch import MAX_MISMATCH, ModelMismatch, link_lengths, plant_robot
from sim_joint.robot import MAX_PAYLOAD_KG, NUM_JOINTS, load_robot
from sim_joint.simulator import STREAMS, ArmSimulator, ScheduledFault, SimConfig


def _link_parameters(robot):
    inertias = [robot.model.inertias[j + 1] for j in range(NUM_JOINTS)]
    return {"mass": np.array([i.mass for i in inertias]), "com": np.array([i.lever for i in inertias]),
            "inertia": np.array([i.inertia for i in inertias]), "armature": np.array(robot.model.armature),
            "friction": robot.friction.copy()}


def test_zero_mismatch_is_the_nominal_arm_bit_for_bit():
    nominal = ArmSimulator(SimConfig(seed=3, payload_kg=1.2))
    zero = ArmSimulator(SimConfig(seed=3, payload_kg=1.2, mismatch=ModelMismatch(0.0, seed=99)))
    assert zero.robot is zero.robot_for_control  # one model: the plant is the controller's
    a, b = nominal.run(1500), zero.run(1500)
    for name in (*STREAMS, "label"):
        np.testing.assert_array_equal(a[name], b[name])


def test_mismatch_perturbs_the_plant_and_leaves_the_controller_nominal():
    sim = ArmSimulator(SimConfig(seed=3, payload_kg=1.2, mismatch=ModelMismatch(0.1, seed=5)))
    nominal = _link_parameters(load_robot(1.2))
    control, plant = _link_parameters(sim.robot_for_control), _link_parameters(sim.robot)
    for key in nominal:
        np.testing.assert_array_equal(control[key], nominal[key])
        assert not np.allclose(plant[key], nominal[key]), key
    assert sim.robot_for_control.payload_kg == 1.2 and sim.robot.payload_kg != 1.2
    streams = sim.run(1500)
    reference = ArmSimulator(SimConfig(seed=3, payload_kg=1.2)).run(1500)
    assert not np.array_equal(streams["tau_meas"], reference["tau_meas"])


def test_each_quantity_moves_within_its_documented_range():
    m = 0.2
    bare = _link_parameters(load_robot(0.0))
    for seed in range(5):
        mismatch = ModelMismatch(m, seed)
        plant = plant_robot(mismatch, 0.0)
        got = _link_parameters(plant)
        # wrist3_Link's mass and centre of mass also carry the payload: none here (estimate 0)
        for key in ("mass", "armature", "friction"):
            ratio = got[key] / bare[key]
            assert np.all(np.abs(ratio - 1.0) <= m + 1e-12), (key, ratio)
        ratio = got["inertia"] / np.where(bare["inertia"] == 0, 1.0, bare["inertia"])
        assert np.all(np.abs(ratio[bare["inertia"] != 0] - 1.0) <= m + 1e-12)
        shift = np.abs(got["com"] - bare["com"])
        assert np.all(shift <= m * link_lengths(plant.model)[:, None] + 1e-12)
        assert np.all(np.linalg.eigvalsh(got["inertia"]) > 0)  # still a physical inertia


def test_true_payload_scales_the_estimate_and_stays_within_the_rating():
    u = float(ModelMismatch(0.3, seed=1).draws()["payload"][0])
    assert ModelMismatch(0.3, seed=1).plant_payload(2.0) == pytest.approx(2.0 * (1 + 0.3 * u))
    for seed in range(20):
        assert 0.0 <= ModelMismatch(0.5, seed).plant_payload(MAX_PAYLOAD_KG) <= MAX_PAYLOAD_KG
        assert ModelMismatch(0.5, seed).plant_payload(0.0) == 0.0
    assert ModelMismatch(0.0, seed=1).plant_payload(2.0) == 2.0


def test_the_perturbation_is_deterministic_per_seed():
    one, again, other = (_link_parameters(plant_robot(ModelMismatch(0.1, seed), 1.0)) for seed in (7, 7, 8))
    for key in one:
        np.testing.assert_array_equal(one[key], again[key])
    assert not np.allclose(one["mass"], other["mass"])
    cfg = SimConfig(seed=2, payload_kg=1.0, mismatch=ModelMismatch(0.1, seed=7))
    np.testing.assert_array_equal(ArmSimulator(cfg).run(500)["q_true"], ArmSimulator(cfg).run(500)["q_true"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_healthy_arm_with_10_percent_mismatch_still_tracks_its_reference(seed):
    cfg = SimConfig(seed=seed, payload_kg=2.0, mismatch=ModelMismatch(0.1, seed=seed))
    s = ArmSimulator(cfg).run(6000)
    error = np.abs(s["q_sensor"] - s["q_ref"])
    # The controller's model is wrong by up to 10 %: the tracking error grows from the nominal
    # arm's 5e-5 rad to about 2e-3 rad, and stays there (no instability).
    assert error[1000:].max() < 5e-3
    assert error[5000:].max() < 1.5 * error[1000:2000].max() + 1e-4
    assert (np.abs(s["tau_cmd"][1000:]) < 0.9 * load_robot().torque_limit).all()  # never saturated


def test_a_fault_still_acts_on_a_mismatched_plant():
    cfg = SimConfig(seed=1, mismatch=ModelMismatch(0.1, seed=1))
    fault = nominal_fault("F6", 30.0)
    s = ArmSimulator(cfg, schedule=[ScheduledFault(0.5, 3, fault)]).run(2000)
    assert (s["tau_meas"] - s["tau_cmd"])[1000:, 3].mean() == pytest.approx(fault.actuator_offset, abs=0.01)


@pytest.mark.parametrize("magnitude, seed", [(-0.1, 0), (MAX_MISMATCH + 0.01, 0), (float("nan"), 0), (0.1, -1),
                                             (0.1, 1.5)])
def test_invalid_mismatch_is_refused(magnitude, seed):
    with pytest.raises(ValueError, match="model mismatch"):
        ModelMismatch(magnitude, seed)


def assert_refused(bench, args: list[str], expected: str, capsys) -> None:
    """Assert that the bench's main ends with exit 2 and `expected` on stderr, no traceback."""
    with pytest.raises(SystemExit) as exit_info:
        bench.main(args)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and expected in err and "Traceback" not in err, (args, err)


def test_the_tolerance_stops_at_the_first_level_with_a_healthy_false_alarm(monkeypatch):
    """bench_mismatch called 20 % the tolerance of a model with an alarm at 10 % and none at 20 %."""
    monkeypatch.syspath_prepend(str(REPO / "bench"))   # the bench scripts import their common.py
    bench = load_script(REPO / "bench" / "bench_mismatch.py")
    rows = [{"mismatch_pct": pct, "healthy_false_alarms": n} for pct, n in ((0.0, 0), (5.0, 0), (10.0, 1), (20.0, 0))]
    assert bench.tolerance_pct(rows) == 5.0
    assert bench.tolerance_pct(rows[::-1]) == 5.0           # in whatever order the levels were given
    assert bench.tolerance_pct([r | {"healthy_false_alarms": 0} for r in rows]) == 20.0
    assert bench.tolerance_pct([{"mismatch_pct": 0.0, "healthy_false_alarms": 2}] + rows[1:]) is None


def test_each_false_alarm_is_a_run_of_one_fault_label_with_its_place_and_length(monkeypatch):
    """bench_mismatch counted label changes to a fault; it now also says which label, where and how long."""
    from types import SimpleNamespace

    from fault_monitor.labels import HEALTHY, get_label

    monkeypatch.syspath_prepend(str(REPO / "bench"))
    bench = load_script(REPO / "bench" / "bench_mismatch.py")
    f1, f2 = get_label("F1"), get_label("F2")
    wrist2 = [None, HEALTHY, f2, f2, f1, HEALTHY, f2, None, f2]   # F2, F1, F2 and F2 again after a gap: 4 alarms
    hops = [(1_000_000_000 + 50_000_000 * i,
             [SimpleNamespace(joint="wrist2_joint", label=lab), SimpleNamespace(joint="wrist3_joint", label=HEALTHY)])
            for i, lab in enumerate(wrist2)]
    runs = bench.alarm_runs(hops, minute=8, origin_ns=1_000_000_000)
    assert [(r["label"], r["at_s"], r["hops"]) for r in runs] == [("F2", 0.1, 2), ("F1", 0.2, 1), ("F2", 0.3, 1),
                                                                  ("F2", 0.4, 1)]
    assert {r["joint"] for r in runs} == {"wrist2_joint"} and {r["minute"] for r in runs} == {8}


def test_each_level_is_seeded_by_its_value_and_bad_levels_are_refused_by_name(monkeypatch, tmp_path, capsys):
    """bench_mismatch seeded a level by its place in --levels: `--levels 0.1` drew other minutes than the default."""
    monkeypatch.syspath_prepend(str(REPO / "bench"))
    bench = load_script(REPO / "bench" / "bench_mismatch.py")
    assert [bench.level_seed(3100, x) for x in (0.0, 0.05, 0.1, 0.2)] == [3100, 3150, 3200, 3300]
    assert bench.level_seed(4100, 0.1) == bench.level_seed(4100, 0.10000001)
    for args, expected in [(["--levels", "0.1", "-0.05"], "--levels must lie in [0, 1)"),
                           (["--levels", "nan"], "--levels must lie in [0, 1)"),
                           (["--levels", "10"], "a fraction: 0.1 is 10 %"),
                           (["--levels", "0.1", "0.1"], "names a level twice"),
                           (["--episodes", "0"], "--episodes must be >= 1"),
                           (["--healthy-minutes", "0"], "--healthy-minutes > 0"),
                           (["--model", str(tmp_path / "none.pt")], "none.pt: model file not found")]:
        assert_refused(bench, args, expected, capsys)


def test_bench_no_commands_refuses_bad_counts_by_name(monkeypatch, tmp_path, capsys):
    """bench_no_commands --onsets-per-class 0 ended in an IndexError traceback; now 0 means the healthy minutes."""
    monkeypatch.syspath_prepend(str(REPO / "bench"))
    bench = load_script(REPO / "bench" / "bench_no_commands.py")
    for args, expected in [(["--onsets-per-class", "-1"], "--onsets-per-class must be >= 0"),
                           (["--healthy-minutes", "0"], "--healthy-minutes must be > 0"),
                           (["--healthy-minutes", "nan"], "--healthy-minutes must be > 0"),
                           (["--model", str(tmp_path / "none.pt")], "none.pt: model file not found")]:
        assert_refused(bench, args, expected, capsys)
    import common    # bench/common.py, as the bench imports it

    monkeypatch.setattr(common, "RESULTS", tmp_path)
    bench.main(["--onsets-per-class", "0", "--healthy-minutes", "0.1"])     # one 8 s healthy stream
    rows = json.loads((tmp_path / "bench_no_commands.json").read_text())["rows"]
    assert [r["class"] for r in rows] == ["F10"] and isinstance(rows[0]["false sensor claims"], int), rows
