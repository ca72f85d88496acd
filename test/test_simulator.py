"""The closed-loop simulation: determinism, tracking, faults acting inside the loop."""

import numpy as np
import pytest

from fault_monitor.labels import get_label
from sim_joint.faults import HEALTHY_JOINT, FaultState, nominal_fault
from sim_joint.integrator import INTEGRATORS
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig, Streams
from sim_joint.trajectory import SineTrajectory

WRIST1 = 3


def test_default_integrator_is_one_rk4_step_per_sample_and_the_reference_is_kept():
    assert SimConfig().integrator == "rk4_1ms" and INTEGRATORS["rk4_1ms"] == ("rk4", 1)
    assert INTEGRATORS["euler_0.1ms"] == ("euler", 10)  # ten 0.1 ms Euler steps: the reference
    with pytest.raises(ValueError, match="unknown integrator 'rk2'"):
        SimConfig(integrator="rk2")


def test_streams_obey_the_fault_equations_the_fault_tests_check():
    """q_sensor and tau_meas are FaultState.sensor_output / actuator_output of the streams.

    (Noise off, so the equations alone are left.)
    """
    onset = 0.2
    sensor, actuator = nominal_fault("F5", 100.0), nominal_fault("F9", 30.0)
    cfg = SimConfig(noise=NoiseConfig(scale=0.0), seed=0)
    sim = ArmSimulator(cfg, schedule=[ScheduledFault(onset, 1, sensor), ScheduledFault(onset, WRIST1, actuator)])
    s = sim.run(600)
    state = FaultState(6)
    state.set(1, sensor)
    state.set(WRIST1, actuator)
    after = slice(int(onset * 1000), None)
    zeros = np.zeros(6)
    expected_y = np.array([state.sensor_output(q, zeros, cfg.noise.resolution) for q in s["q_true"][after]])
    np.testing.assert_array_equal(s["q_sensor"][after], expected_y)
    expected_tau = np.array([state.actuator_output(t.copy(), sim.robot.torque_limit) for t in s["tau_cmd"][after]])
    np.testing.assert_array_equal(s["tau_meas"][after], expected_tau)
    assert np.abs(s["q_sensor"][after, 1] - s["q_true"][after, 1]).max() > 0.01  # the fault is really there


def test_same_seed_same_streams_other_seed_other_noise():
    a = ArmSimulator(SimConfig(seed=5)).run(300)
    b = ArmSimulator(SimConfig(seed=5)).run(300)
    c = ArmSimulator(SimConfig(seed=6)).run(300)
    for name in ("q_sensor", "tau_meas", "tau_cmd", "q_true"):
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["q_sensor"], c["q_sensor"])


def test_chunked_advance_gives_the_same_samples_as_one_run():
    whole = ArmSimulator(SimConfig(seed=2)).run(250)
    sim = ArmSimulator(SimConfig(seed=2))
    parts = Streams(250)
    for start in range(0, 250, 7):
        sim.advance(parts, start, min(7, 250 - start))
    np.testing.assert_array_equal(whole["q_sensor"], parts["q_sensor"])
    np.testing.assert_array_equal(whole["tau_meas"], parts["tau_meas"])


def test_healthy_arm_tracks_its_reference_to_encoder_noise():
    s = ArmSimulator(SimConfig(seed=1)).run(3000)
    error = s["q_sensor"] - s["q_ref"]
    assert np.sqrt((error ** 2).mean(axis=0)).max() < 5e-5  # rad; noise 1e-5 plus quantisation
    assert (s["label"] == 10).all()


def test_encoder_quantisation_and_noise_free_mode():
    cfg = SimConfig(noise=NoiseConfig(scale=0.0), seed=0)
    s = ArmSimulator(cfg).run(50)
    resolution = cfg.noise.resolution
    steps = s["q_sensor"] / resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)


def test_torque_stays_within_limits_even_when_a_joint_runs_away():
    sim = ArmSimulator(SimConfig(seed=0), schedule=[ScheduledFault(0.2, 1, nominal_fault("F3", 100.0))])
    s = sim.run(2500)
    assert np.abs(s["tau_cmd"]).max() <= 100.0 + 1e-9
    assert np.abs(s["q_true"]).max() < 3.05 + 0.1  # the stop holds the joint near its limit


def test_actuator_offset_is_hidden_by_the_loop_and_shows_as_a_tracking_error():
    onset = 1.0
    fault = nominal_fault("F6", 30.0)
    s = ArmSimulator(SimConfig(seed=3), schedule=[ScheduledFault(onset, WRIST1, fault)]).run(2500)
    error = (s["q_sensor"] - s["q_ref"])[:, WRIST1]
    before, after = np.abs(error[500:1000]).mean(), np.abs(error[1500:]).mean()
    assert after > 20 * before
    # the delivered (measured) torque differs from the command by exactly f_a, plus noise
    delivered_minus_cmd = (s["tau_meas"] - s["tau_cmd"])[1500:, WRIST1]
    assert delivered_minus_cmd.mean() == pytest.approx(fault.actuator_offset, abs=0.01)
    assert (s["label"][:1000, WRIST1] == 10).all() and (s["label"][1000:, WRIST1] == 6).all()


def test_controller_sees_the_faulty_sensor():
    # A sensor gain makes the controller drive the TRUE joint to q_ref / lambda.
    fault = nominal_fault("F1", 100.0)
    traj = SineTrajectory(amplitude=(0.0,) * 6)
    s = ArmSimulator(SimConfig(trajectory=traj, seed=0), schedule=[ScheduledFault(0.0, 2, fault)]).run(3000)
    q_ref = s["q_ref"][-1, 2]
    # y settles near q_ref (a residual error remains: the controller's gravity model is
    # evaluated at the wrong, sensed, configuration); the arm itself sits near q_ref / lambda.
    assert s["q_sensor"][-1, 2] == pytest.approx(q_ref, abs=3e-3)
    assert s["q_true"][-1, 2] == pytest.approx(q_ref / fault.sensor_gain, abs=4e-3)
    assert abs(s["q_true"][-1, 2] - q_ref) > 0.15


def test_clearing_a_fault_restores_the_label():
    schedule = [ScheduledFault(0.1, 0, nominal_fault("F4", 100.0)), ScheduledFault(0.3, 0, HEALTHY_JOINT)]
    s = ArmSimulator(SimConfig(seed=0), schedule=schedule).run(500)
    assert (s["label"][150:300, 0] == get_label("F4").class_id).all()
    assert (s["label"][300:, 0] == 10).all()


def test_trajectory_beyond_the_velocity_limit_is_refused():
    with pytest.raises(ValueError, match="velocity limit"):
        ArmSimulator(SimConfig(trajectory=SineTrajectory(amplitude=(2.0,) * 6, frequency=(1.0,) * 6,
                                                         offset=(0.0,) * 6)))


def test_a_sensor_offset_without_gravity_load_is_hidden_by_the_loop():
    """Documented limit (README "What we learned").

    On shoulder_joint (vertical axis) the controller tracks the offset sensor perfectly, so after the
    transient dSensor and the torque look exactly like a healthy joint's; on upperArm_joint gravity
    betrays it.
    """
    def run(joint, fault):
        schedule = [] if fault is None else [ScheduledFault(0.5, joint, fault)]
        return ArmSimulator(SimConfig(seed=7), schedule=schedule).run(3000)

    healthy = run(0, None)
    for joint, visible in ((0, False), (1, True)):
        faulty = run(joint, nominal_fault("F2", 100.0))
        error, healthy_error = faulty["q_sensor"] - faulty["q_ref"], healthy["q_sensor"] - healthy["q_ref"]
        d_error = error[1500:, joint] - healthy_error[1500:, joint]
        d_torque = faulty["tau_meas"][1500:, joint] - healthy["tau_meas"][1500:, joint]
        error_shift = abs(d_error.mean()) / 1e-5          # in units of the encoder noise
        torque_shift = abs(d_torque.mean()) / 0.05         # in units of the torque-sensor noise
        if visible:
            assert error_shift > 3 or torque_shift > 3
        else:
            assert error_shift < 0.5 and torque_shift < 0.5
