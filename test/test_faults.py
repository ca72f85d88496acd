"""Fault maths: y = lambda q + f_b, tau = rho tau_cmd + f_a, labels of parameter sets, edge values."""

import numpy as np
import pytest

from fault_monitor.labels import LABELS, HEALTHY, get_label
from sim_joint.faults import (
    ACTUATOR_GAIN_RANGE, ACTUATOR_OFFSET_RANGE_FRACTION, SENSOR_GAIN_RANGE, SENSOR_OFFSET_RANGE_RAD,
    FaultState, JointFault, fault_for, label_of, nominal_fault, sample_fault, validate,
)


RESOLUTION = 2 * np.pi / 2 ** 19  # the simulator's encoder (NoiseConfig default)
NO_NOISE = np.zeros(2)


def test_sensor_and_actuator_equations():
    state = FaultState(2)
    state.set(0, JointFault(sensor_gain=0.9, sensor_offset=0.01))
    state.set(1, JointFault(actuator_gain=0.8, actuator_offset=-2.0))
    q = np.array([1.0, 2.0])
    np.testing.assert_allclose(state.sensor_output(q, NO_NOISE, RESOLUTION), [0.9 * 1.0 + 0.01, 2.0],
                               atol=RESOLUTION / 2)
    np.testing.assert_allclose(state.actuator_output(np.array([10.0, 10.0]), np.array([100.0, 100.0])),
                               [10.0, 0.8 * 10.0 - 2.0])


def test_sensor_output_is_noisy_then_quantised_to_the_encoder():
    state = FaultState(2)
    state.set(1, JointFault(sensor_gain=0.8, sensor_offset=-0.02))
    q, noise = np.array([0.3, -1.1]), np.array([4e-5, -3e-5])
    y = state.sensor_output(q, noise, RESOLUTION)
    np.testing.assert_allclose(y / RESOLUTION, np.round(y / RESOLUTION), atol=1e-6)  # whole encoder counts
    np.testing.assert_allclose(y, [0.3 + 4e-5, 0.8 * (-1.1 - 3e-5) - 0.02], atol=RESOLUTION / 2)
    # the velocity estimate is the same faulty sensor's derivative: lambda (v + n)
    np.testing.assert_allclose(state.sensor_velocity(np.array([0.5, 0.5]), np.array([1e-3, 1e-3])),
                               [0.501, 0.8 * 0.501])


def test_actuator_output_saturates_at_the_drive_limit():
    state = FaultState(2)
    state.set(0, JointFault(actuator_offset=5.0))
    tau = state.actuator_output(np.array([28.0, -45.0]), np.array([30.0, 30.0]))
    np.testing.assert_array_equal(tau, [30.0, -30.0])


def test_sensor_malfunction_lambda_zero_freezes_at_the_last_reading():
    state = FaultState(1)
    last = np.round(0.42 / RESOLUTION) * RESOLUTION  # a reading is a whole number of counts
    state.set(0, nominal_fault("F3", 100.0), last_reading=last)
    assert state.sensor_gain[0] == 0.0
    for q in (0.0, 1.0, -3.0):
        assert state.sensor_output(np.array([q]), np.array([1e-5]), RESOLUTION)[0] == last
    assert state.labels[0] is get_label("F3")


def test_actuator_malfunction_rho_zero_delivers_no_torque():
    state = FaultState(1)
    state.set(0, nominal_fault("F7", 100.0))
    assert state.actuator_output(np.array([55.0]), np.array([100.0]))[0] == 0.0
    assert state.labels[0] is get_label("F7")


@pytest.mark.parametrize("label", LABELS, ids=lambda label: label.code)
def test_sampled_and_nominal_faults_carry_their_label_and_stay_in_range(label):
    rng = np.random.default_rng(0)
    for _ in range(50):
        f = sample_fault(label, 30.0, rng)
        assert label_of(f) is label
        if 0 < f.sensor_gain < 1:
            assert SENSOR_GAIN_RANGE[0] <= f.sensor_gain <= SENSOR_GAIN_RANGE[1]
        if f.sensor_offset:
            assert SENSOR_OFFSET_RANGE_RAD[0] <= abs(f.sensor_offset) <= SENSOR_OFFSET_RANGE_RAD[1]
        if 0 < f.actuator_gain < 1:
            assert ACTUATOR_GAIN_RANGE[0] <= f.actuator_gain <= ACTUATOR_GAIN_RANGE[1]
        if f.actuator_offset:
            lo, hi = ACTUATOR_OFFSET_RANGE_FRACTION
            assert lo * 30.0 <= abs(f.actuator_offset) <= hi * 30.0
    assert label_of(nominal_fault(label, 30.0)) is label


def test_offsets_take_both_signs():
    rng = np.random.default_rng(1)
    signs = {np.sign(sample_fault("F6", 100.0, rng).actuator_offset) for _ in range(40)}
    assert signs == {-1.0, 1.0}


def test_invalid_parameters_are_refused():
    for bad in (JointFault(sensor_gain=1.2), JointFault(actuator_gain=-0.1), JointFault(sensor_offset=float("nan"))):
        with pytest.raises(ValueError):
            validate(bad)


def test_overrides_that_change_the_class_are_refused():
    with pytest.raises(ValueError, match="turn F6 into F9"):
        fault_for("F6", 100.0, sensor_gain=0.5)
    assert fault_for("F6", 100.0, actuator_offset=1.5).actuator_offset == 1.5


def test_healthy_joint_is_f10():
    assert label_of(JointFault()) is HEALTHY
