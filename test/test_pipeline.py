"""MonitorPipeline without ROS: serialized messages in, verdicts out; every bad-input case counted."""

import tracemalloc

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from model_fixtures import write_untrained_model

from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import encode_joint_states, feed_arrays
from fault_monitor.robot_model import build_robot_model
from fault_monitor.ros.stamps import to_time
from fault_monitor.verdict import State
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

MS = 1_000_000
T0 = 1_000_000 * MS  # stamps start at 1000 s
STREAM_KEYS = ("q_sensor", "v_sensor", "tau_meas", "q_ref", "qd_ref", "tau_cmd")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return load_model(write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt"))


@pytest.fixture(scope="module")
def eq12(tmp_path_factory):
    return load_model(write_untrained_model(tmp_path_factory.mktemp("e") / "e.pt", kind="two_channel"))


@pytest.fixture(scope="module")
def streams():
    out = ArmSimulator(SimConfig(seed=4)).run(1500)
    return {k: out[k] for k in STREAM_KEYS}


@pytest.fixture(scope="module")
def robot():
    return build_robot_model(None, JOINT_NAMES)


def make(model, robot, **kw):
    return MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES, hop=50, **kw), robot, clock_ns=lambda: 0)


def message(stamp, names, position, velocity=(), effort=()):
    msg = JointState(name=list(names), position=[float(x) for x in position],
                     velocity=[float(x) for x in velocity], effort=[float(x) for x in effort])
    msg.header.stamp = to_time(stamp)
    return serialize_message(msg)


def feed(p, s, rows, commands=True, mutate=None, names=JOINT_NAMES, base=T0):
    """Message by message; `mutate(k, stamp, states_bytes)` may replace or drop (None) a states message."""
    out = []
    stamps = base + np.asarray(list(rows)) * MS
    rows = list(rows)
    states = encode_joint_states(names, stamps, s["q_sensor"][rows], s["v_sensor"][rows], s["tau_meas"][rows])
    refs = encode_joint_states(names, stamps, s["q_ref"][rows], s["qd_ref"][rows], s["tau_cmd"][rows])
    for k, stamp, state, ref in zip(rows, stamps, states, refs):
        if mutate is not None:
            state = mutate(k, int(stamp), state)
        if state is not None:
            out.extend(p.add("joint_states", state, 1).hops)
        if commands:
            out.extend(p.add("joint_commands", ref, 1).hops)
    out.extend(p.flush().hops)
    return out


def classified(hops):
    return [(stamp, vs) for stamp, vs in hops if any(v.raw_label is not None for v in vs)]


def test_windows_are_classified_at_every_hop_once_full(model, robot, streams):
    p = make(model, robot)
    hops = feed(p, streams, range(800))
    stamps = [s for s, _ in hops]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all((s - T0) % (50 * MS) == 0 for s in stamps)
    done = classified(hops)
    # the first complete window: N1 samples after the residual filter's warm-up
    assert done and (done[0][0] - T0) // MS >= 256 + 60 - 1
    assert all(v.state in (State.CLASSIFIED, State.LOW_CONFIDENCE) for _, vs in done for v in vs)
    assert all(len(v.probabilities) == 10 for _, vs in done for v in vs)


def test_any_queue_size_gives_the_same_verdicts(model, robot, streams):
    """The node (queue of 25) and replay (bag order) feed the same bytes: label for label equal."""
    a = feed(make(model, robot), streams, range(900))
    b = feed(make(model, robot, queue_limit=1), streams, range(900))
    c = feed(make(model, robot, queue_limit=1000), streams, range(900))
    for other in (b, c):
        assert [s for s, _ in a] == [s for s, _ in other]
        assert [[v.probabilities for v in vs] for _, vs in a] == [[v.probabilities for v in vs] for _, vs in other]


def test_alignment_is_by_stamp_not_arrival(model, robot, streams):
    """Commands arriving 30 ms after the states (another process, a slower path): the same windows."""
    interleaved = classified(feed(make(model, robot), streams, range(700)))
    p = make(model, robot)
    stamps = T0 + np.arange(700) * MS
    states = encode_joint_states(JOINT_NAMES, stamps, streams["q_sensor"][:700], streams["v_sensor"][:700],
                                 streams["tau_meas"][:700])
    refs = encode_joint_states(JOINT_NAMES, stamps, streams["q_ref"][:700], streams["qd_ref"][:700],
                               streams["tau_cmd"][:700])
    out = []
    for k in range(730):
        if k < 700:
            out.extend(p.add("joint_states", states[k], 1).hops)
        if k >= 30:
            out.extend(p.add("joint_commands", refs[k - 30], 1).hops)
    out.extend(p.flush().hops)
    late = {s: vs for s, vs in classified(out)}
    for stamp, vs in interleaved:
        assert [v.probabilities for v in late[stamp]] == [v.probabilities for v in vs]


def test_a_gap_invalidates_windows_until_refilled(model, robot, streams):
    p = make(model, robot)
    hops = feed(p, streams, [k for k in range(1400) if not 600 <= k < 620])
    c = p.streams["joint_states"].counters
    assert c.gaps == 1 and c.dropped_samples == 20
    after = [(s - T0) // MS for s, vs in hops if s > T0 + 620 * MS and vs[0].raw_label is not None]
    assert after and after[0] >= 620 + 60 + 256 - 1   # refill + warm-up, never across the gap
    gap_windows = [vs for s, vs in hops if T0 + 600 * MS <= s < T0 + (620 + 316) * MS]
    assert all(v.state is State.INSUFFICIENT_DATA for vs in gap_windows for v in vs)


def test_bad_values_are_counted(model, robot, streams):
    def corrupt(k, stamp, data):
        q, v, e = streams["q_sensor"][k].copy(), streams["v_sensor"][k], streams["tau_meas"][k]
        if k == 300:
            q[2] = np.nan
            return message(stamp, JOINT_NAMES, q, v, e)
        if k == 310:
            return message(stamp, JOINT_NAMES, q, v, e[:4])            # effort length differs from name
        if k == 320:
            return message(stamp, JOINT_NAMES, q, v, ())               # no effort
        if k == 330:
            return message(0, JOINT_NAMES, q, v, e)                    # zero stamp
        if k == 340:
            return message(T0 + 335 * MS, JOINT_NAMES, q, v, e)        # duplicate stamp
        if k == 350:
            return b"\x00\x01\x00\x00garbage"                          # undecodable bytes
        if k == 360:
            return message(stamp, list(JOINT_NAMES[:5]) + ["gripper"], q, v, e)   # unknown + missing joint
        return data

    p = make(model, robot)
    feed(p, streams, range(700), mutate=corrupt)
    r = p.streams["joint_states"].counters.rejected
    c = p.streams["joint_states"].counters
    assert (r["non_finite"], r["length_mismatch"], r["missing_effort"], r["zero_stamp"], r["duplicate_stamp"],
            r["undecodable"]) == (1, 1, 1, 1, 1, 1)
    assert c.unknown_joint_messages == 1 and c.missing_joint_messages == 1
    assert c.messages == 700


def test_out_of_order_samples_are_counted_and_used(model, robot, streams):
    order = list(range(700))
    order[400], order[401] = order[401], order[400]
    p = make(model, robot)
    hops = feed(p, streams, order)
    assert p.streams["joint_states"].counters.out_of_order == 1
    assert classified(hops)


def test_a_restart_resets_once_per_stream_and_recovers(model, robot, streams):
    p = make(model, robot)
    feed(p, streams, range(500))
    before = (p.classifier.windows_classified, p.classifier.windows_sensor_only)
    feed(p, streams, range(500, 1400), mutate=lambda k, stamp, d: message(
        stamp - 400_000 * MS, JOINT_NAMES, streams["q_sensor"][k], streams["v_sensor"][k], streams["tau_meas"][k]))
    # the commands keep the old time base: only the states restarted; windows wait for commands
    assert p.streams["joint_states"].counters.restarts == 1
    assert p.streams["joint_commands"].counters.restarts == 0
    classified_since = p.classifier.windows_classified - before[0]
    assert classified_since > 0 and p.classifier.windows_sensor_only - before[1] == classified_since


def test_both_streams_restarting_resume_labels(model, robot, streams):
    p = make(model, robot)
    feed(p, streams, range(600), base=T0 + 10_000 * MS)
    again = feed(p, streams, range(1300))   # 10 s earlier: a restarted simulator
    assert p.streams["joint_states"].counters.restarts == 1
    assert p.streams["joint_commands"].counters.restarts == 1
    assert classified(again)[-1][1][0].state in (State.CLASSIFIED, State.LOW_CONFIDENCE)


@pytest.mark.parametrize("ahead_s", [3600.0, 2.0 ** 31 - 1 - 2000])  # the latter: sec = INT32_MAX
def test_one_stamp_far_ahead_is_an_outlier_not_an_hour_of_hops(model, robot, streams, ahead_s):
    def future(k, stamp, data):
        if k == 500:
            return message(stamp + int(ahead_s * 1e9), JOINT_NAMES, streams["q_sensor"][k], streams["v_sensor"][k],
                           streams["tau_meas"][k])
        return data

    p = make(model, robot)
    tracemalloc.start()
    hops = feed(p, streams, range(1000), mutate=future)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert p.streams["joint_states"].counters.rejected["future_stamp"] == 1
    assert p.streams["joint_states"].counters.jumps_forward == 0
    assert len(hops) <= 1000 // 50 + 2 and peak < 200e6


def test_a_real_forward_jump_is_bounded_and_reported(model, robot, streams):
    p = make(model, robot)
    feed(p, streams, range(600))
    out = []
    later = 600_000 * MS
    stamps = T0 + later + np.arange(600, 1400) * MS
    rows = slice(600, 1400)
    states = encode_joint_states(JOINT_NAMES, stamps, streams["q_sensor"][rows], streams["v_sensor"][rows],
                                 streams["tau_meas"][rows])
    refs = encode_joint_states(JOINT_NAMES, stamps, streams["q_ref"][rows], streams["qd_ref"][rows],
                               streams["tau_cmd"][rows])
    events = []
    for s, r in zip(states, refs):
        for stream, data in (("joint_states", s), ("joint_commands", r)):
            result = p.add(stream, data, 1)
            out.extend(result.hops)
            events.extend(result.events)
    assert [e.kind for e in events] == ["jump_forward", "jump_forward"]
    assert len(out) <= 800 // 50 + 2


def test_without_commands_the_residual_model_diagnoses_the_sensor_side(model, robot, streams):
    hops = feed(make(model, robot), streams, range(700), commands=False)
    done = classified(hops)
    assert done and all(v.state in (State.SENSOR_ONLY, State.LOW_CONFIDENCE) for _, vs in done for v in vs)


def test_without_commands_an_eq12_model_makes_no_claims(eq12, streams):
    hops = feed(MonitorPipeline(eq12, PipelineConfig(joints=JOINT_NAMES), None, clock_ns=lambda: 0), streams,
                range(700), commands=False)
    assert hops and all(v.state is State.NO_REFERENCE and v.label is None for _, vs in hops[-5:] for v in vs)


def test_stale_after_timeout(model, robot, streams):
    p = make(model, robot, stale_timeout_s=0.5)
    feed(p, streams, range(100))   # every message arrives at 1 ns on the pipeline's clock
    assert not p.tick(int(0.2e9)).hops
    assert not p.tick(1 + int(0.5e9) - 1).hops   # 1 ns short of the timeout: not yet
    stale = p.tick(1 + int(0.5e9)).hops          # the timeout exactly: every joint STALE
    assert stale and all(v.state is State.STALE for v in stale[0][1])


def test_messages_split_per_joint_group_are_merged_by_stamp(model, robot, streams):
    """Some drivers publish one JointState per joint group with the same stamp."""
    p = make(model, robot)
    out = []
    for k in range(700):
        stamp = T0 + k * MS
        for group in (slice(0, 3), slice(3, 6)):
            out += p.add("joint_states", message(stamp, JOINT_NAMES[group], streams["q_sensor"][k][group],
                                                 streams["v_sensor"][k][group], streams["tau_meas"][k][group]), 1).hops
        out += p.add("joint_commands", message(stamp, JOINT_NAMES, streams["q_ref"][k], (), streams["tau_cmd"][k]),
                     1).hops
    out += p.flush().hops
    assert classified(out)


def test_a_publisher_cycling_name_orders_does_not_grow_memory(model, robot, streams):
    p = make(model, robot)
    rng = np.random.default_rng(0)
    for k in range(3000):
        order = rng.permutation(6)
        names = [JOINT_NAMES[i] for i in order]
        p.add("joint_states", message(T0 + k * MS, names, streams["q_sensor"][k % 1500][order],
                                      streams["v_sensor"][k % 1500][order], streams["tau_meas"][k % 1500][order]), 1)
    assert len(p.streams["joint_states"]._columns) <= 64


def test_feed_arrays_is_the_message_path(model, robot, streams):
    a = feed(make(model, robot), streams, range(900))
    stamps = T0 + np.arange(900) * MS
    b = feed_arrays(make(model, robot), stamps, JOINT_NAMES, {k: v[:900] for k, v in streams.items()}).hops
    assert [[v.probabilities for v in vs] for _, vs in a] == [[v.probabilities for v in vs] for _, vs in b]


def test_config_is_validated():
    with pytest.raises(ValueError, match="distinct"):
        PipelineConfig(joints=("a", "a"))
    with pytest.raises(ValueError, match="confidence"):
        PipelineConfig(joints=("a",), confidence_threshold=2.0)
    with pytest.raises(ValueError, match="stale_timeout_s"):
        PipelineConfig(joints=("a",), stale_timeout_s=float("inf"))
