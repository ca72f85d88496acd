"""What the status page shows, from real messages: tiles, label changes, the fused signal (no ROS graph)."""

import json

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from fault_monitor.dashboards.live_status import FusedSampler, JointStatus, LiveStatus, StatusBoard, load_fusion
from fault_monitor.ros.fault_label import fault_label_message
from fault_monitor.ros.stamps import to_time
from fault_monitor.fusion import Fusion, fuse
from fault_monitor.labels import CODES, HEALTHY, get_label
from fault_monitor.verdict import JointVerdict, State

MS = 1_000_000
T0 = 1_797_000_000 * 1_000_000_000
JOINTS = ["shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint"]


def verdict(joint: str, code: str | None, end_ns: int, state: State = State.CLASSIFIED, since_ns: int = T0,
            confidence: float = 0.9) -> JointVerdict:
    label = get_label(code) if code else None
    probabilities = tuple(confidence if c == code else (1 - confidence) / 9 for c in CODES)
    return JointVerdict(joint, state, label, label, confidence, probabilities, since_ns, end_ns - 255 * MS, end_ns,
                        1.5)


def label_message(codes: dict[str, str | None], end_ns: int, **kwargs):
    return fault_label_message([verdict(j, c, end_ns, **kwargs) for j, c in codes.items()], "aubo_i3", end_ns)


def test_joint_status_decodes_the_fault_label_contract():
    msg = label_message({"wrist1_joint": "F6"}, T0 + 500 * MS, since_ns=T0 + 100 * MS)
    status = JointStatus.from_status(msg.status[0])
    assert status.joint == "wrist1_joint" and status.label == "F6" and status.level == 2
    assert status.message == "F6 actuator_offset" and status.confidence == pytest.approx(0.9)
    assert status.since_ns == T0 + 100 * MS and status.window_end_ns == T0 + 500 * MS
    assert status.state == "classified" and status.latency_ms == pytest.approx(1.5)
    assert status.to_json()["level_name"] == "ERROR"
    unlabelled = JointStatus.from_status(label_message({"wrist1_joint": None}, T0, state=State.INSUFFICIENT_DATA)
                                         .status[0])
    assert unlabelled.label == "" and unlabelled.level == 1 and unlabelled.message.startswith("insufficient data")
    assert unlabelled.confidence is None  # no window classified yet: no confidence to chart


def test_board_logs_each_label_change_once_with_a_sequence_number():
    board = StatusBoard(history=3)
    first = board.update([JointStatus.from_status(s) for s in label_message(
        {"wrist1_joint": "F10", "wrist2_joint": "F10"}, T0).status], T0)
    assert [(c.joint, c.previous, c.label) for c in first] == [("wrist1_joint", "", "F10"), ("wrist2_joint", "", "F10")]
    same = board.update([JointStatus.from_status(s) for s in label_message({"wrist1_joint": "F10"}, T0 + MS).status],
                        T0 + MS)
    assert same == []
    [change] = board.update([JointStatus.from_status(s) for s in label_message(
        {"wrist1_joint": "F6"}, T0 + 2 * MS).status], T0 + 2 * MS)
    assert (change.previous, change.label, change.level, change.seq) == ("F10", "F6", 2, 3)
    assert change.stamp_ns == T0 + 2 * MS
    assert board.current["wrist1_joint"].label == "F6" and len(board.changes) == 3


def cdr(stamp_ns: int, names: list[str], position, effort=None) -> bytes:
    msg = JointState(name=names, position=[float(x) for x in position],
                     effort=[] if effort is None else [float(x) for x in effort])
    msg.header.stamp = to_time(stamp_ns)
    return serialize_message(msg)


def test_fused_sampler_pairs_by_stamp_and_matches_fuse():
    rng = np.random.default_rng(0)
    n = 200
    sensor, reference, torque = rng.normal(size=(3, len(JOINTS), n))
    fusion = Fusion(mode="two_channel")
    sampler = FusedSampler(fusion, None, rate_hz=100.0)
    for k in range(n):  # commands arrive one sample late: pairing must go by stamp, not arrival
        sampler.add_state(cdr(T0 + k * MS, JOINTS, sensor[:, k], torque[:, k]))
        if k:
            sampler.add_command(cdr(T0 + (k - 1) * MS, JOINTS, reference[:, k - 1]))
    message = sampler.drain()
    kept = list(range(0, n - 1, 10))
    assert message["t"] == pytest.approx([(T0 + k * MS) / 1e9 for k in kept])
    expected = fuse(sensor[:, kept], reference[:, kept], torque[:, kept], fusion)  # (J, C, T)
    assert message["joints"] == JOINTS and message["channels"] == 2
    np.testing.assert_allclose(np.array(message["values"]), expected, rtol=1e-4)
    assert sampler.drain() is None


def test_fused_sampler_maps_joints_by_name_when_the_model_lists_them():
    fusion = Fusion(a=(1.0, 10.0), b=(0.0, 0.0))
    sampler = FusedSampler(fusion, ["b", "a"], rate_hz=100.0)
    sampler.add_command(cdr(T0, ["a", "b"], [1.0, 2.0]))
    sampler.add_state(cdr(T0, ["a", "b"], [0.5, 0.0], [0.0, 0.0]))
    message = sampler.drain()
    assert message["joints"] == ["b", "a"]
    assert message["values"] == [[[-2.0]], [[-5.0]]]  # b: 1 * (0 - 2), a: 10 * (0.5 - 1)


def test_fused_sampler_counts_streams_it_cannot_use():
    sampler = FusedSampler(Fusion(), None, rate_hz=100.0)   # six coefficients
    sampler.add_command(cdr(T0, ["a"], [1.0]))
    sampler.add_state(cdr(T0, ["a"], [0.5], [0.0]))
    assert sampler.drain() is None and sampler.unusable == 1 and "6 fusion coefficients" in sampler.problem


def test_load_fusion_prefers_the_model_file_and_falls_back_to_defaults(tmp_path, monkeypatch):
    import fault_monitor.dashboards.live_status as status_module

    monkeypatch.setattr(status_module, "share_path", lambda relative: tmp_path / relative)  # no model trained yet
    fusion, joints, source = load_fusion(None)
    assert fusion == Fusion() and joints is None and "defaults" in source
    info = tmp_path / "dcnn.json"
    info.write_text(json.dumps({"fusion": Fusion(mode="two_channel").to_dict(), "joint_names": JOINTS}))
    fusion, joints, source = load_fusion(info)
    assert fusion.mode == "two_channel" and joints == JOINTS and source == str(info)
    info.write_text("{\"fusion\": {\"a\": [1]}}")
    with pytest.raises(ValueError, match="no usable 'fusion'"):
        load_fusion(info)
    with pytest.raises(FileNotFoundError):
        load_fusion(tmp_path / "missing.json")


def test_live_status_hello_then_updates_without_repeats():
    live = LiveStatus(Fusion(), None, "defaults", fused_rate_hz=50.0)
    live.on_fault_label(label_message({j: "F10" for j in JOINTS}, T0))
    hello = live.hello()
    assert [s["joint"] for s in hello["status"]["joints"]] == JOINTS
    assert [c["seq"] for c in hello["changes"]] == [1, 2, 3, 4, 5, 6]
    assert hello["labels"]["F6"] == "actuator_offset" and hello["fusion"]["source"] == "defaults"
    assert hello["confidence"]["wrist1_joint"] == [(T0 / 1e9, 0.9)]
    first = live.updates()
    assert [u["type"] for u in first] == ["change"] * 6 + ["status"]  # the page skips seq <= what hello had
    assert live.updates() == []
    live.on_fault_label(label_message({"wrist1_joint": "F6", "wrist2_joint": HEALTHY.code}, T0 + 50 * MS))
    updates = live.updates()
    assert [u["type"] for u in updates] == ["change", "status"]
    assert updates[0]["change"]["label"] == "F6" and updates[0]["change"]["seq"] == 7
    assert live.snapshot()["label_messages"] == 2
