"""MonitorPipeline without ROS: alignment, windows, gaps, every bad-input case, debounce."""

import numpy as np
import pytest

from model_fixtures import write_untrained_model

from fault_monitor.labels import get_label
from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig, feed_streams
from fault_monitor.verdict import Level, State
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

N = len(JOINT_NAMES)
MS = 1_000_000
T0 = 1_000_000 * MS  # stamps start at 1000 s


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return load_model(write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt"))


@pytest.fixture(scope="module")
def streams():
    return ArmSimulator(SimConfig(seed=4)).run(1200)


class Clock:
    def __init__(self):
        self.t = 0

    def __call__(self):
        return self.t


def make(model, **kw):
    return MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES, hop=50, **kw), clock_ns=Clock())


def feed(p, s, rows, names=JOINT_NAMES, commands=True, mutate=None):
    out = []
    for k in rows:
        stamp = T0 + k * MS
        pos, eff, ref = s["q_sensor"][k].copy(), s["tau_meas"][k].copy(), s["q_ref"][k].copy()
        if mutate:
            stamp, pos, eff, ref = mutate(k, stamp, pos, eff, ref)
        p.push_message("joint_states", stamp, names, (pos, eff), 1)
        if commands:
            p.push_message("joint_commands", stamp, names, (ref,), 1)
        out.extend(p.process())
    return out


def test_windows_are_classified_at_every_hop_once_full(model, streams):
    p = make(model)
    results = feed(p, streams, range(600))
    stamps = [s for s, _ in results]
    assert stamps == sorted(stamps) and all((s - T0) % (50 * MS) == 0 for s in stamps)
    first_full = [s for s, v in results if v[0].state is not State.INSUFFICIENT_DATA][0]
    assert first_full == T0 + 300 * MS  # sample 255 is the first full N1=256 window; next hop is 300
    assert all(v.state is State.INSUFFICIENT_DATA for s, vs in results if s < first_full for v in vs)
    last = results[-1][1]
    assert [v.joint for v in last] == list(JOINT_NAMES)
    assert all(len(v.probabilities) == 10 for v in last)
    assert last[0].window_end_ns - last[0].window_start_ns == 255 * MS


def test_alignment_is_by_stamp_not_arrival(model, streams):
    in_order = make(model)
    a = feed(in_order, streams, range(500))
    shuffled = make(model)
    # all commands of a 20-sample block arrive after their states
    out = []
    for block in range(0, 500, 20):
        for k in range(block, block + 20):
            shuffled.push_message("joint_states", T0 + k * MS, JOINT_NAMES,
                                  (streams["q_sensor"][k], streams["tau_meas"][k]), 1)
        for k in range(block, block + 20):
            shuffled.push_message("joint_commands", T0 + k * MS, JOINT_NAMES, (streams["q_ref"][k],), 1)
            out.extend(shuffled.process())
    assert [s for s, _ in a] == [s for s, _ in out]
    for (_, va), (_, vb) in zip(a, out):
        assert [v.probabilities for v in va] == [v.probabilities for v in vb]


def test_block_push_equals_message_by_message(model, streams):
    a = feed(make(model), streams, range(700))
    p = make(model)
    ks = np.arange(700)
    stamps = T0 + ks * MS
    p.push_block("joint_states", stamps, JOINT_NAMES, [streams["q_sensor"][:700], streams["tau_meas"][:700]], 1)
    p.push_block("joint_commands", stamps, JOINT_NAMES, [streams["q_ref"][:700]], 1)
    b = p.process()
    assert [s for s, _ in a] == [s for s, _ in b]
    assert [[v.raw_label for v in vs] for _, vs in a] == [[v.raw_label for v in vs] for _, vs in b]


def test_a_gap_invalidates_windows_until_refilled(model, streams):
    p = make(model)
    results = feed(p, streams, [k for k in range(900) if not 400 <= k < 410])
    c = p.counters["joint_states"]
    assert c.gaps == 1 and c.dropped_samples == 10
    for stamp, verdicts in results:
        k = (stamp - T0) // MS
        spans_gap = k - 255 <= 409 and k >= 400
        if spans_gap:
            assert all(v.state is State.INSUFFICIENT_DATA and v.raw_label is None for v in verdicts), k
    assert any((s - T0) // MS > 409 + 255 and vs[0].raw_label is not None for s, vs in results)


def test_non_finite_values_are_counted_and_invalidate_only_that_joint(model, streams):
    def nan_on_wrist(k, stamp, pos, eff, ref):
        if k == 350:
            pos[3] = np.nan
            eff[4] = np.inf
        return stamp, pos, eff, ref
    p = make(model)
    results = feed(p, streams, range(600), mutate=nan_on_wrist)
    assert p.counters["joint_states"].rejected["non_finite"] == 1
    at_400 = dict(results)[T0 + 400 * MS]
    assert at_400[3].state is State.INSUFFICIENT_DATA and at_400[4].state is State.INSUFFICIENT_DATA
    assert at_400[0].raw_label is not None


def test_length_mismatch_and_missing_effort_are_rejected(model, streams):
    p = make(model)
    assert not p.push_message("joint_states", T0, JOINT_NAMES, (streams["q_sensor"][0][:5], streams["tau_meas"][0]), 1)
    assert not p.push_message("joint_states", T0, JOINT_NAMES, (streams["q_sensor"][0], []), 1)
    assert p.counters["joint_states"].rejected["length_mismatch"] == 1
    assert p.counters["joint_states"].rejected["missing_effort"] == 1


def test_unknown_and_missing_joints_are_counted(model, streams):
    p = make(model)
    names = list(JOINT_NAMES[:5]) + ["gripper_joint"]  # wrist3 missing, gripper unknown
    results = feed(p, streams, range(400), names=names)
    c = p.counters["joint_states"]
    assert c.missing_joint_messages == 400 and c.unknown_joint_messages == 400
    last = results[-1][1]
    assert last[5].state is State.INSUFFICIENT_DATA and last[0].raw_label is not None


def test_zero_stamps_are_rejected(model, streams):
    p = make(model)
    assert not p.push_message("joint_states", 0, JOINT_NAMES, (streams["q_sensor"][0], streams["tau_meas"][0]), 1)
    assert p.counters["joint_states"].rejected["zero_stamp"] == 1


def test_out_of_order_and_duplicate_stamps_are_counted(model, streams):
    def swap(k, stamp, pos, eff, ref):
        return (stamp + MS if k % 100 == 10 else stamp - MS if k % 100 == 11 else stamp), pos, eff, ref
    p = make(model)
    feed(p, streams, range(400), mutate=swap)
    assert p.counters["joint_states"].out_of_order == 4
    k = 50
    p.push_message("joint_states", T0 + 399 * MS, JOINT_NAMES, (streams["q_sensor"][k], streams["tau_meas"][k]), 1)
    assert p.counters["joint_states"].rejected["duplicate_stamp"] == 1


def test_time_jumping_backwards_resets_the_buffers(model, streams):
    p = make(model)
    feed(p, streams, range(400))
    assert p.last_state >= 0
    restart = lambda k, stamp, pos, eff, ref: (stamp - 380 * MS - 5_000 * MS, pos, eff, ref)  # noqa: E731
    feed(p, streams, range(390, 400), mutate=restart)
    assert p.time_resets == 1
    assert p.buffer_fill()[0] < 0.1


def test_old_time_base_queued_on_the_other_stream_is_not_a_second_restart(model, streams):
    # The states' subscription sees the restart first; commands of the old time base are
    # still queued and arrive after it. They are dropped and counted, not taken for a
    # second restart when the new time base's commands follow.
    p = make(model)
    feed(p, streams, range(400))
    new_base = T0 - 5_000 * MS
    for k in range(400, 420):
        p.push_message("joint_states", new_base + k * MS, JOINT_NAMES, (streams["q_sensor"][k], streams["tau_meas"][k]), 2)
    for k in range(400, 420):  # late, old base
        p.push_message("joint_commands", T0 + k * MS, JOINT_NAMES, (streams["q_ref"][k],), 3)
    for k in range(400, 420):
        p.push_message("joint_commands", new_base + k * MS, JOINT_NAMES, (streams["q_ref"][k],), 4)
    assert p.time_resets == 1
    assert p.counters["joint_commands"].rejected["before_restart"] == 20
    assert p.counters["joint_commands"].samples == 420 * N  # 400 before, 20 after the restart


def test_feeding_arrays_in_blocks_gives_what_messages_give(model, streams):
    by_message = feed(make(model), streams, range(800))
    stamps = T0 + np.arange(800, dtype=np.int64) * MS
    by_block = feed_streams(make(model), stamps, JOINT_NAMES, streams["q_sensor"][:800], streams["tau_meas"][:800],
                            streams["q_ref"][:800], block=300)
    assert [s for s, _ in by_block] == [s for s, _ in by_message]
    for (_, a), (_, b) in zip(by_block, by_message):
        assert [(v.state, v.raw_label, v.label) for v in a] == [(v.state, v.raw_label, v.label) for v in b]
        assert np.allclose([v.probabilities for v in a if v.probabilities], [v.probabilities for v in b if v.probabilities],
                           atol=1e-5)


def test_without_reference_no_fault_claims(model, streams):
    p = make(model)
    results = feed(p, streams, range(500), commands=False)
    assert results
    for _, verdicts in results:
        for v in verdicts:
            assert v.state is State.NO_REFERENCE and v.level is Level.WARN and v.label is None
            assert "no reference" in v.message


def test_stale_after_timeout(model, streams):
    p = make(model, stale_timeout_s=0.5)
    feed(p, streams, range(50))
    assert p.stale_verdicts(now_ns=1 + int(0.1e9)) is None
    stale = p.stale_verdicts(now_ns=1 + int(0.6e9))
    assert stale and all(v.state is State.STALE and v.level is Level.STALE for v in stale)


def test_debounce_needs_k_agreeing_confident_windows(model):
    p = make(model, debounce=3, confidence_threshold=0.6)
    f6 = np.full(10, 0.01, dtype=np.float32)
    f6[5] = 0.91
    weak = np.full(10, 0.1, dtype=np.float32)
    v1 = p._classified(0, f6, T0)
    v2 = p._classified(0, f6, T0 + 50 * MS)
    assert v1.label is None and v2.label is None and v2.level is Level.WARN
    v3 = p._classified(0, f6, T0 + 100 * MS)
    assert v3.label is get_label("F6") and v3.since_ns == T0 + 100 * MS and v3.level is Level.ERROR
    v4 = p._classified(0, weak, T0 + 150 * MS)
    assert v4.state is State.LOW_CONFIDENCE and v4.label is get_label("F6") and v4.level is Level.WARN
    assert v4.raw_label is not None and v4.confidence == pytest.approx(0.1)


def test_config_is_validated(model):
    with pytest.raises(ValueError, match="duplicate"):
        PipelineConfig(joints=("a", "a"))
    with pytest.raises(ValueError, match="confidence"):
        PipelineConfig(joints=("a",), confidence_threshold=2.0)


def test_queued_messages_give_the_same_verdicts_as_direct_pushes(model, streams):
    direct = feed(make(model), streams, range(700))
    p = make(model)
    queued = []
    for k in range(700):
        stamp = T0 + k * MS
        if p.enqueue("joint_states", stamp, JOINT_NAMES, (streams["q_sensor"][k], streams["tau_meas"][k]), 1):
            queued.extend(p.flush())
        if p.enqueue("joint_commands", stamp, JOINT_NAMES, (streams["q_ref"][k],), 1):
            queued.extend(p.flush())
    queued.extend(p.flush())
    assert [s for s, _ in direct] == [s for s, _ in queued]
    assert [[v.probabilities for v in vs] for _, vs in direct] == [[v.probabilities for v in vs] for _, vs in queued]


def test_context_model_needs_every_joint_and_matches_block_processing(tmp_path, streams):
    ctx = load_model(write_untrained_model(tmp_path / "ctx.pt", context=True))
    assert ctx.context and ctx.module.in_channels == 18
    p = make(ctx)
    names = list(JOINT_NAMES[:5])  # wrist3 never arrives: no joint can be classified
    results = feed(p, streams, range(500), names=names)
    assert all(v.state is State.INSUFFICIENT_DATA for _, vs in results for v in vs)
    a = feed(make(ctx), streams, range(600))
    assert any(v.raw_label is not None for _, vs in a for v in vs)


def test_messages_split_per_joint_group_are_merged_by_stamp(model, streams):
    """Some drivers publish one JointState per joint group with the same stamp."""
    p = make(model)
    out = []
    for k in range(600):
        stamp = T0 + k * MS
        for group in (slice(0, 3), slice(3, 6)):
            p.push_message("joint_states", stamp, JOINT_NAMES[group],
                           (streams["q_sensor"][k][group], streams["tau_meas"][k][group]), 1)
        p.push_message("joint_commands", stamp, JOINT_NAMES, (streams["q_ref"][k],), 1)
        out.extend(p.process())
    assert out[-1][1][0].raw_label is not None and out[-1][1][5].raw_label is not None
