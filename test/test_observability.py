"""Observability: ambiguity sets and canonical labels, computed from the residuals of real windows."""

import numpy as np
import pytest

from fault_monitor.labels import get_label
from fault_monitor.model_input import InputSpec
from fault_monitor.observability import (HIDDEN_MODES, ObservabilityConfig, ambiguity_set, canonical, hidden_modes,
                                         set_masks)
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
