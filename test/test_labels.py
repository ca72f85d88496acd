"""The label set contract F1..F10."""

import pytest

from fault_monitor.labels import CODES, HEALTHY, LABELS, FaultKind, UnknownLabelError, get_label, markdown_table


def test_ten_labels_f10_healthy_and_codes_in_order():
    assert CODES == tuple(f"F{i}" for i in range(1, 11))
    assert HEALTHY.code == "F10" and not HEALTHY.is_fault
    assert all(label.is_fault for label in LABELS[:-1])
    assert [label.index for label in LABELS] == list(range(10))


def test_table_of_the_issue():
    names = [label.name for label in LABELS]
    assert names == ["sensor_gain", "sensor_offset", "sensor_malfunction", "actuator_gain", "mixed_gain",
                     "actuator_offset", "actuator_malfunction", "mixed_offset", "mixed_sensor_gain_actuator_offset",
                     "healthy"]
    assert get_label("F9").sensor is FaultKind.GAIN and get_label("F9").actuator is FaultKind.OFFSET


def test_lookup_by_code_name_and_id():
    assert get_label("f6") is get_label("actuator_offset") is get_label(6)
    for bad in ("F11", "F0", 0, 11, "gain", True):
        with pytest.raises(UnknownLabelError):
            get_label(bad)


def test_readme_table_matches_the_code():
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert markdown_table() in readme


def test_alpha_refusal_is_the_one_check_behind_every_alpha_flag():
    from fault_monitor.labels import MAX_ALPHA, alpha_refusal
    assert alpha_refusal("--alpha", None) == "" and alpha_refusal("--alpha", 0.0) == ""
    assert alpha_refusal("--alpha", MAX_ALPHA) == ""
    assert alpha_refusal("--alphas", float("nan")) == "--alphas must lie in [0, 4], got nan"
    assert alpha_refusal("--alpha", -1.0) == "--alpha must lie in [0, 4], got -1.0"
