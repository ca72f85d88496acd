"""The residual front end on the real simulator: what each residual reacts to, and what it cannot see."""

import math

import numpy as np
import pytest

from fault_monitor.labels import get_label
from fault_monitor.residuals import RESIDUAL_FIELDS, WARM_UP_SAMPLES, ResidualConfig, ResidualFilter
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.sensor_estimator import EstimatorConfig
from sim_joint.faults import nominal_fault
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig

ONSET = 1500
STEADY = slice(3000, 5000)    # well after the onset: the estimator has settled


@pytest.fixture(scope="module")
def robot():
    return build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=1.5))


MISFIT_SCALED = ResidualConfig(estimator=EstimatorConfig(misfit_scaling=True))
TORQUE_LEAD = ResidualConfig(torque_lead=1)
RESTARTING = ResidualConfig(estimator=EstimatorConfig(restart_jump=math.radians(0.1)))


def run(robot, code=None, joint=0, seed=1, config=ResidualConfig()):
    schedule = [] if code is None else [ScheduledFault(ONSET / 1000, joint, nominal_fault(
        get_label(code), float(robot.torque_limit[joint])))]
    out = ArmSimulator(SimConfig(payload_kg=1.5, seed=seed), schedule=schedule).run(5000)
    return out, ResidualFilter(robot, config).process(out["q_sensor"], out["v_sensor"], out["tau_meas"])


@pytest.mark.parametrize("config", [ResidualConfig(), MISFIT_SCALED, TORQUE_LEAD, RESTARTING],
                         ids=["plain", "misfit_scaled", "torque_lead", "restarting"])
def test_blocks_of_any_size_give_the_same_residuals(robot, config):
    out, whole = run(robot, "F3", 2, config=config)
    f = ResidualFilter(robot, config)
    parts = [f.process(out["q_sensor"][s:s + 37], out["v_sensor"][s:s + 37], out["tau_meas"][s:s + 37])
             for s in range(0, 5000, 37)]
    for name in RESIDUAL_FIELDS:
        assert np.array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name)), name
    assert not whole.valid[:WARM_UP_SAMPLES].any() and whole.valid[WARM_UP_SAMPLES:].all()


def test_without_misfit_scaling_the_misfit_is_one(robot):
    _, b = run(robot, "F3", 2)
    assert np.array_equal(b.misfit, np.ones_like(b.misfit))


@pytest.mark.parametrize("code", [None, "F2", "F4", "F6"])
def test_the_misfit_stays_at_one_while_the_small_error_model_holds(robot, code):
    """Healthy, actuator faults and a small sensor offset: the fit explains r_m, nothing is deflated."""
    _, b = run(robot, code, 2, config=MISFIT_SCALED)
    assert b.misfit.min() == 1.0 and b.misfit[STEADY].mean() < 1.2


def test_a_frozen_encoder_deflates_its_neighbours_offset_z(robot):
    """A gross sensor fault breaks the fit; without the misfit a healthy neighbour reads as a 1000-sigma offset."""
    _, plain = run(robot, "F3", 2)
    _, scaled = run(robot, "F3", 2, config=MISFIT_SCALED)
    assert scaled.misfit[STEADY].min() > 50
    raw_z = np.abs(plain.offset[STEADY] / plain.offset_std[STEADY]).mean(axis=0)
    deflated_z = np.abs(scaled.offset[STEADY] / (scaled.offset_std[STEADY] * scaled.misfit[STEADY])).mean(axis=0)
    neighbours = [1, 3, 4]
    assert raw_z[neighbours].min() > 300 and deflated_z[neighbours].max() < 0.02 * raw_z[neighbours].min()
    np.testing.assert_array_equal(scaled.offset_std, plain.offset_std)   # observability reads the information alone
    np.testing.assert_allclose(scaled.offset_single * scaled.misfit, plain.offset_single)


def test_healthy_arm_leaves_the_model_residual_at_noise_level(robot):
    _, b = run(robot)
    assert np.abs(b.r_m[STEADY].mean(axis=0)).max() < 0.01
    assert np.abs(b.jump[WARM_UP_SAMPLES:]).max() < math.radians(0.01)


@pytest.mark.parametrize("code, span", [("F4", STEADY), ("F6", STEADY), ("F7", slice(ONSET + 100, ONSET + 400))])
def test_actuator_faults_leave_the_model_residual_alone(robot, code, span):
    """r_m uses the measured torque: whatever the actuator does, the dynamics hold.

    (Until a limp joint falls into its mechanical stop: that contact torque is a real external torque.)
    """
    _, healthy = run(robot)
    _, faulty = run(robot, code, 2)
    assert np.abs(faulty.r_m[span].mean(axis=0) - healthy.r_m[span].mean(axis=0)).max() < 0.02
    assert np.abs(np.degrees(faulty.offset[span].mean(axis=0))).max() < 0.6


@pytest.mark.parametrize("joint", [1, 2, 3])
def test_a_sensor_offset_is_estimated_on_its_own_joint(robot, joint):
    out, b = run(robot, "F2", joint)
    offset = np.degrees(b.offset[STEADY].mean(axis=0))
    assert offset[joint] == pytest.approx(-2.0, abs=0.5)             # the estimate is q - y = -f_b
    assert np.abs(np.delete(offset, joint)).max() < 0.6               # not blamed on a neighbour
    assert np.degrees(b.jump[ONSET])[joint] == pytest.approx(2.0, abs=0.05)    # the onset: a step no velocity explains


@pytest.mark.parametrize("joint", [0, 5])
def test_an_offset_on_a_joint_the_dynamics_ignore_leaves_no_trace(robot, joint):
    """shoulder_joint's angle never enters the dynamics; the payload sits on wrist3_joint's axis."""
    _, healthy = run(robot)
    _, b = run(robot, "F2", joint)
    assert np.abs(b.r_m[STEADY] - healthy.r_m[STEADY]).max() < 0.02
    assert np.degrees(b.offset_std[STEADY, joint]).min() > 4.0         # the estimator keeps its prior: unknown


def test_a_sensor_gain_is_estimated_as_kappa(robot):
    _, b = run(robot, "F1", 0)
    assert b.gain[STEADY, 0].mean() == pytest.approx(1 / 0.85 - 1, abs=0.03)


def test_robot_model_changes_the_residual(robot):
    """The payload the controller was told matters: a wrong payload shows in r_m."""
    out, _ = run(robot)
    wrong = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=0.0))
    b = ResidualFilter(wrong).process(out["q_sensor"], out["v_sensor"], out["tau_meas"])
    assert np.abs(b.r_m[STEADY].mean(axis=0)).max() > 0.1


def test_misfit_scaling_travels_in_the_model_metadata_and_older_models_read_as_off():
    assert ResidualConfig.from_dict(MISFIT_SCALED.to_dict()) == MISFIT_SCALED
    older = ResidualConfig().to_dict()
    del older["estimator"]["misfit_scaling"]          # metadata written before the option existed
    assert ResidualConfig.from_dict(older).estimator.misfit_scaling is False
    older["estimator"]["misfit_scaling"] = "yes"
    with pytest.raises(ValueError, match="misfit_scaling must be true or false, got 'yes'"):
        ResidualConfig.from_dict(older)


@pytest.mark.parametrize("code, joint", [("F4", 2), ("F6", 2), ("F6", 4), ("F7", 1)])
def test_with_the_torque_paired_to_the_period_it_drives_an_actuator_onset_leaves_r_m_alone(robot, code, joint):
    """The simulator's tau_meas at k is the torque it applies from k on (torque_lead 1).

    Read as the torque that acted up to k (torque_lead 0), the onset's torque step is paired with an
    acceleration that has not answered it yet, and r_m spikes on the faulty joint (a sensor-like trace of an
    actuator fault); paired with the period it drives, r_m stays at the model's error. Noise-free, so that the
    onset is all there is.
    """
    schedule = [ScheduledFault(ONSET / 1000, joint, nominal_fault(get_label(code), float(robot.torque_limit[joint])))]
    out = ArmSimulator(SimConfig(payload_kg=1.5, seed=1, noise=NoiseConfig(scale=0.0)), schedule=schedule).run(2500)
    streams = out["q_sensor"], out["v_sensor"], out["tau_meas"]
    onset = slice(ONSET, ONSET + 100)
    as_read = np.abs(ResidualFilter(robot).process(*streams).r_m[onset, joint]).max()
    paired = np.abs(ResidualFilter(robot, TORQUE_LEAD).process(*streams).r_m[onset, joint]).max()
    assert as_read > 0.05 and paired < 0.01, (as_read, paired)


def test_torque_lead_travels_in_the_model_metadata_and_older_models_read_as_zero():
    assert ResidualConfig.from_dict(TORQUE_LEAD.to_dict()) == TORQUE_LEAD
    older = TORQUE_LEAD.to_dict()
    del older["torque_lead"]                          # metadata written before the option existed
    assert ResidualConfig.from_dict(older).torque_lead == 0
    for bad, reason in ((2, "must be one of \\(0, 1\\) samples, got 2"), ("1", "an integer number of samples, got '1'"),
                        (True, "an integer number of samples, got True")):
        with pytest.raises(ValueError, match=reason):
            ResidualConfig.from_dict(older | {"torque_lead": bad})


@pytest.mark.parametrize("code", [None, "F2", "F1"])
def test_the_fit_forgets_its_past_at_a_sensor_step_only(robot, code):
    """With restart_jump: one restart at a sensor fault's onset step, none on a healthy arm or without it."""
    out, _ = run(robot, code, 1)
    for config, expected in ((ResidualConfig(), 0), (RESTARTING, 0 if code is None else 1)):
        f = ResidualFilter(robot, config)
        b = f.process(out["q_sensor"], out["v_sensor"], out["tau_meas"])
        assert f.estimator.restarts == expected
    if code is not None:   # right after the step the fit knows only the samples since it: the prior's spread
        assert b.offset_std[ONSET + 1, 1] > 10 * b.offset_std[ONSET - 1, 1]


def test_restart_jump_travels_in_the_model_metadata_and_older_models_never_restart():
    config = RESTARTING.to_dict()
    assert ResidualConfig.from_dict(config).estimator.restart_jump == pytest.approx(math.radians(0.1))
    del config["estimator"]["restart_jump"]
    assert ResidualConfig.from_dict(config).estimator.restart_jump == 0.0
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="restart_jump must be a finite angle >= 0 rad"):
            EstimatorConfig(restart_jump=bad)


def test_the_offset_gain_correlation_is_a_correlation(robot):
    _, b = run(robot, "F2", 2)
    corr = b.offset_gain_corr[WARM_UP_SAMPLES + 10:]
    assert np.all(np.abs(corr) <= 1.0) and np.abs(corr).max() > 0.5


def test_the_fit_age_counts_the_samples_since_the_fit_last_forgot_its_past(robot):
    """fit_age (s): from the stream's start, from 1 ms again at a restart; the same for every joint."""
    out, _ = run(robot, "F2", 1)
    streams = out["q_sensor"], out["v_sensor"], out["tau_meas"]
    plain = ResidualFilter(robot).process(*streams).fit_age
    assert np.allclose(plain[:, 0], np.arange(1, 5001) * 1e-3) and np.all(plain == plain[:, :1])
    f = ResidualFilter(robot, RESTARTING)
    age = f.process(*streams).fit_age[:, 0]
    step = int(np.flatnonzero(np.diff(age) < 0)[0]) + 1     # the onset's step: the one restart
    assert f.estimator.restarts == 1 and abs(step - ONSET) <= 1
    assert age[step] == pytest.approx(1e-3) and age[-1] == pytest.approx((5000 - step) * 1e-3)
    assert np.allclose(age[:step], np.arange(1, step + 1) * 1e-3)
    f.reset()
    assert f.process(*(s[:10] for s in streams)).fit_age[-1, 0] == pytest.approx(0.010)
