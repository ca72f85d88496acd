"""Observability: ambiguity sets and canonical labels, computed from the residuals of real windows."""

import numpy as np
import pytest

from fault_monitor.labels import get_label
from fault_monitor.model_input import InputSpec
from fault_monitor.observability import (HIDDEN_MODES, ObservabilityConfig, ambiguity_set, canonical, hidden_modes,
                                         set_masks, window_label, window_labels)
from fault_monitor.residuals import RESIDUAL_FIELDS, ResidualFilter
from fault_monitor.robot_model import RobotParameters, build_robot_model
from sim_joint.faults import nominal_fault
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, ScheduledFault, SimConfig

MODE = {name: i for i, name in enumerate(HIDDEN_MODES)}


def hidden(*names):
    out = np.zeros(len(HIDDEN_MODES), dtype=bool)
    for name in names:
        out[MODE[name]] = True
    return out


def codes(labels):
    return sorted(label.code for label in labels)


def test_hidden_offset_makes_twins():
    h = hidden("sensor_offset", "sensor_offset_after_onset")
    assert codes(ambiguity_set(get_label("F2"), h)) == ["F10", "F2"]
    assert codes(ambiguity_set(get_label("F8"), h)) == ["F6", "F8"]
    assert codes(ambiguity_set(get_label("F1"), h)) == ["F1"]
    assert canonical(get_label("F2"), h) is get_label("F10")
    assert canonical(get_label("F8"), h) is get_label("F6")


def test_hidden_gain_and_no_commands():
    h = hidden("sensor_gain")
    assert codes(ambiguity_set(get_label("F5"), h)) == ["F4", "F5"]
    assert canonical(get_label("F9"), h) is get_label("F6")
    h = hidden("actuator")
    assert codes(ambiguity_set(get_label("F6"), h)) == ["F10", "F4", "F6", "F7"]
    assert canonical(get_label("F9"), h) is get_label("F1")
    assert codes(ambiguity_set(get_label("F3"), h)) == ["F3"]      # a frozen encoder is always visible


def test_a_gain_like_an_offset_makes_gain_offset_twins_not_healthy_ones():
    h = hidden("sensor_gain_vs_offset")
    assert codes(ambiguity_set(get_label("F1"), h)) == ["F1", "F2"]
    assert codes(ambiguity_set(get_label("F2"), h)) == ["F1", "F2"]
    assert codes(ambiguity_set(get_label("F9"), h)) == ["F8", "F9"]
    assert codes(ambiguity_set(get_label("F10"), h)) == ["F10"]
    assert codes(ambiguity_set(get_label("F5"), h)) == ["F5"]           # no label has a sensor offset and actuator gain
    assert canonical(get_label("F1"), h) is get_label("F2") and canonical(get_label("F9"), h) is get_label("F8")
    # twins of twins are not twins: a gain like an offset, the smallest offset like healthy
    both = hidden("sensor_gain_vs_offset", "sensor_offset")
    assert codes(ambiguity_set(get_label("F1"), both)) == ["F1", "F2"]
    assert codes(ambiguity_set(get_label("F2"), both)) == ["F1", "F10", "F2"]


def test_set_masks_match_ambiguity_sets():
    labels = np.array([get_label("F2").index, get_label("F6").index, get_label("F10").index])
    h = np.stack([hidden("sensor_offset")] * 3)
    masks = set_masks(labels, h)
    assert masks.sum(axis=1).tolist() == [2, 2, 2]


@pytest.fixture(scope="module")
def windows():
    """Per-joint residual signals of real windows: F2 on each joint, 0.5 s after the onset."""
    robot = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=0.5))
    spec = InputSpec()
    out = {}
    for joint in range(6):
        sim = ArmSimulator(SimConfig(payload_kg=0.5, seed=2), schedule=[ScheduledFault(
            1.0, joint, nominal_fault(get_label("F2"), float(robot.torque_limit[joint])))])
        s = sim.run(4000)
        b = ResidualFilter(robot, spec.residual).process(s["q_sensor"], s["v_sensor"], s["tau_meas"])
        streams = {k: s[k].T for k in ("q_sensor", "v_sensor", "q_ref", "tau_meas", "tau_cmd")}
        streams |= {k: getattr(b, k).T for k in RESIDUAL_FIELDS}
        out[joint] = spec.signals(streams)[joint]            # (C, T) of the faulty joint
    return out


def test_offsets_hidden_exactly_where_the_dynamics_ignore_the_angle(windows):
    config = ObservabilityConfig()
    steady = {j: w[None, :, 2000:2512] for j, w in windows.items()}
    flags = {j: hidden_modes(w, np.array([j]), True, config)[0] for j, w in steady.items()}
    assert flags[0][MODE["sensor_offset"]] and flags[5][MODE["sensor_offset"]]       # shoulder, wrist3: never
    assert not flags[1][MODE["sensor_offset"]] and not flags[2][MODE["sensor_offset"]]
    onset = hidden_modes(windows[0][None, :, 900:1412], np.array([0]), True, config)[0]
    assert not onset[MODE["sensor_offset"]] and onset[MODE["sensor_offset_after_onset"]]   # the onset shows it


def test_hidden_share_by_joint_counts_windows_with_twins():
    from fault_monitor.metrics import hidden_share_by_joint, hidden_share_table

    f2, f6 = get_label("F2").index, get_label("F6").index
    none = np.zeros(len(HIDDEN_MODES), dtype=bool)
    offset_hidden = none.copy()
    offset_hidden[HIDDEN_MODES.index("sensor_offset")] = True
    truth = np.array([f2, f2, f2, f6])
    hidden = np.array([offset_hidden, offset_hidden, none, none])
    table = hidden_share_by_joint(truth, hidden, np.array([0, 0, 0, 1]), ["a", "b"])
    assert table["a"]["F2"] == pytest.approx(2 / 3) and table["a"]["F6"] is None
    assert table["b"]["F6"] == 0.0
    text = hidden_share_table(table)
    assert "| a | – | 67 | –" in text and text.count("\n") == 3


def signals_with(offset_std, gain_std, corr, length=64):
    """Own-joint signals of one window with these estimator standard errors and correlation, nothing else."""
    from fault_monitor.observability import SIGNAL

    out = np.zeros((1, len(SIGNAL), length), dtype=np.float32)
    out[0, SIGNAL["tau_cmd"]] = np.linspace(-5.0, 5.0, length)
    out[0, SIGNAL["offset_std"]], out[0, SIGNAL["gain_std"]] = offset_std, gain_std
    out[0, SIGNAL["offset_gain_corr"]] = corr
    return out


def test_correlated_estimates_hide_gain_from_offset_but_not_from_healthy():
    """Marginal standard errors decide gain vs offset; with the other held at zero, each vs healthy."""
    config = ObservabilityConfig(gain_vs_offset=True)
    # gain_std 0.03: 3 sigma is 0.09 > kappa_min, but with rho 0.99 the gain alone has 0.03 * 0.14
    flags = hidden_modes(signals_with(0.001, 0.03, 0.99), np.array([2]), True, config)[0]
    assert flags[MODE["sensor_gain_vs_offset"]] and not flags[MODE["sensor_gain"]]
    assert not flags[MODE["sensor_offset"]]
    uncorrelated = hidden_modes(signals_with(0.001, 0.03, 0.0), np.array([2]), True, config)[0]
    assert uncorrelated[MODE["sensor_gain"]] and uncorrelated[MODE["sensor_gain_vs_offset"]]
    # with the true sizes: a large gain is told from an offset where the smallest would not be
    sizes = np.array([[0.0, 0.5, 0.0]])   # kappa 0.5 > 3 x 0.03
    assert not hidden_modes(signals_with(0.001, 0.03, 0.99), np.array([2]), True, config, sizes)[0][
        MODE["sensor_gain_vs_offset"]]
    # an offset's twin gain: its own size against the offset's marginal standard error
    offset = np.array([[0.02, 0.0, 0.0]])
    assert hidden_modes(signals_with(0.01, 0.001, 0.99), np.array([2]), True, config, offset)[0][
        MODE["sensor_gain_vs_offset"]]
    assert not hidden_modes(signals_with(0.001, 0.001, 0.99), np.array([2]), True, config, offset)[0][
        MODE["sensor_gain_vs_offset"]]


def test_models_before_the_gain_offset_rule_keep_their_marginal_rule():
    """Old metadata has no gain_vs_offset: read as off, the correlation ignored, no gain-offset twins."""
    old = ObservabilityConfig(gain_vs_offset=True).to_dict()
    assert ObservabilityConfig.from_dict(old).gain_vs_offset is True
    del old["gain_vs_offset"]
    config = ObservabilityConfig.from_dict(old)
    assert config.gain_vs_offset is False and ObservabilityConfig().gain_vs_offset is False   # the shipped rule
    flags = hidden_modes(signals_with(0.001, 0.03, 0.99), np.array([2]), True, config)[0]
    assert flags[MODE["sensor_gain"]] and not flags[MODE["sensor_gain_vs_offset"]]
    old["gain_vs_offset"] = "yes"
    with pytest.raises(ValueError, match="gain_vs_offset must be true or false, got 'yes'"):
        ObservabilityConfig.from_dict(old)


def test_a_gain_and_an_offset_that_both_look_healthy_look_alike():
    h = hidden("sensor_offset", "sensor_gain")
    assert codes(ambiguity_set(get_label("F2"), h)) == ["F1", "F10", "F2"]
    assert codes(ambiguity_set(get_label("F1"), h)) == ["F1", "F10", "F2"]


def offset_window(offset, offset_std=0.001, jump=0.0, length=64):
    """One window whose estimator reads `offset` (rad) at `offset_std`, a jump of `jump` rad in its middle."""
    from fault_monitor.observability import SIGNAL

    out = signals_with(offset_std, 0.01, 0.0, length)
    out[0, SIGNAL["offset_z"]] = offset / offset_std
    out[0, SIGNAL["jump"], length // 2] = jump
    return out


def test_an_estimate_that_excludes_every_fault_offset_rules_the_offset_out():
    """bench_mismatch: a healthy upperArm under 5 % model error read 0.13 deg and was called F2."""
    config = ObservabilityConfig(offset_rule_out=True, offset_floor=(0.0, 7.0, 0.0, 0.0, 0.0, 0.0))
    ruled_out = MODE["sensor_offset_ruled_out"]
    joint = np.array([1])
    small = np.radians(0.13)
    assert hidden_modes(offset_window(small, 1.6e-4), joint, True, config)[0][ruled_out]
    assert hidden_modes(offset_window(-small, 1.6e-4), joint, True, config)[0][ruled_out]   # either sign
    # a real offset of the fault model's smallest size is never ruled out, nor one seen at its onset
    assert not hidden_modes(offset_window(np.radians(1.0), 1.6e-4), joint, True, config)[0][ruled_out]
    assert not hidden_modes(offset_window(small, 1.6e-4, jump=np.radians(1.0)), joint, True, config)[0][ruled_out]
    # the margin is the joint's floor times the standard error: 0.13 deg at std 0.1 deg excludes 1 deg
    # (0.13 + 7 x 0.1 < 1), at std 0.2 deg it cannot
    assert hidden_modes(offset_window(small, np.radians(0.1)), joint, True, config)[0][ruled_out]
    assert not hidden_modes(offset_window(small, np.radians(0.2)), joint, True, config)[0][ruled_out]
    # a rule of models whose estimate restarts at an onset: off, nothing is ruled out
    off = ObservabilityConfig(offset_floor=config.offset_floor)
    assert not hidden_modes(offset_window(small, 1.6e-4), joint, True, off)[0][ruled_out]
    # and it makes no twins: the ambiguity set is the label's own
    assert codes(ambiguity_set(get_label("F2"), hidden("sensor_offset_ruled_out"))) == ["F2"]


def test_the_rule_out_waits_for_the_fit_to_settle_after_it_forgot_its_past():
    """Unseen episode 20 (seed 20261215): a 1.38 deg F8 on wrist1_joint read 0.5 +- 0.06 deg 0.4 s after the onset.

    Ruled out there, the monitor counted F6 for 8 windows. With offset_rule_out_settle_s the rule
    waits until every sample of the window has that much fit behind it.
    """
    from fault_monitor.observability import SIGNAL

    ruled_out, joint = MODE["sensor_offset_ruled_out"], np.array([3])
    at_once = ObservabilityConfig(offset_rule_out=True)
    waiting = ObservabilityConfig(offset_rule_out=True, offset_rule_out_settle_s=2.0)
    window = offset_window(np.radians(0.5), np.radians(0.06))
    window[0, SIGNAL["fit_age"]] = np.linspace(0.4, 0.9, window.shape[-1])    # 0.4 s after the restart
    assert hidden_modes(window, joint, True, at_once)[0][ruled_out]
    assert not hidden_modes(window, joint, True, waiting)[0][ruled_out]
    window[0, SIGNAL["fit_age"]] = np.linspace(2.0, 2.5, window.shape[-1])
    assert hidden_modes(window, joint, True, waiting)[0][ruled_out]
    window[0, SIGNAL["fit_age"], -1] = 0.001                                   # a restart in its last sample
    assert not hidden_modes(window, joint, True, waiting)[0][ruled_out]


def test_models_before_the_settling_wait_rule_out_at_once_and_bad_waits_are_refused():
    saved = ObservabilityConfig(offset_rule_out=True, offset_rule_out_settle_s=2.0).to_dict()
    assert ObservabilityConfig.from_dict(saved).offset_rule_out_settle_s == 2.0
    del saved["offset_rule_out_settle_s"]
    assert ObservabilityConfig.from_dict(saved).offset_rule_out_settle_s == 0.0
    for bad in (-1.0, float("nan"), float("inf"), True, "2"):
        with pytest.raises(ValueError, match="offset_rule_out_settle_s must be a finite number of seconds >= 0"):
            ObservabilityConfig.from_dict(saved | {"offset_rule_out_settle_s": bad})


def test_a_window_counts_an_offset_its_data_exclude_as_the_healthy_twin():
    """window_label: what the tracker counts a window as and evaluate scores beside the network's word."""
    ruled_out, largest = hidden("sensor_offset_ruled_out"), hidden("sensor_offset", "sensor_offset_largest")
    assert window_label(get_label("F2"), ruled_out).code == "F10"
    assert window_label(get_label("F8"), ruled_out).code == "F6"     # the actuator's offset stays
    assert window_label(get_label("F8"), largest).code == "F6"
    assert window_label(get_label("F2"), largest).code == "F10"
    for code in ("F1", "F3", "F5", "F6", "F9", "F10"):                # no sensor offset claimed: its own word
        assert window_label(get_label(code), ruled_out).code == code
        assert window_label(get_label(code), largest).code == code
    assert window_label(get_label("F2"), hidden()).code == "F2"
    rows = np.stack([ruled_out, largest, hidden(), ruled_out])
    labels = np.array([get_label(c).index for c in ("F8", "F2", "F8", "F1")])
    assert [f"F{i + 1}" for i in window_labels(labels, rows)] == ["F6", "F10", "F8", "F1"]


def test_models_before_the_rule_out_read_it_as_off_and_bad_values_are_refused():
    saved = ObservabilityConfig(offset_rule_out=True).to_dict()
    assert ObservabilityConfig.from_dict(saved).offset_rule_out is True
    del saved["offset_rule_out"]
    assert ObservabilityConfig.from_dict(saved).offset_rule_out is False
    saved["offset_rule_out"] = 1
    with pytest.raises(ValueError, match="offset_rule_out must be true or false, got 1"):
        ObservabilityConfig.from_dict(saved)


def test_the_channels_observability_reads_are_the_front_ends():
    from fault_monitor.model_input import RESIDUAL_SIGNALS
    from fault_monitor.observability import SIGNAL

    assert SIGNAL == {name: i for i, name in enumerate(RESIDUAL_SIGNALS)}
