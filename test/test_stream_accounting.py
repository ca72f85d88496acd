"""Bad messages beside a good stream: each counted once under its own reason, the good stream untouched.

What a third publisher on /joint_states does (bench/bench_soak.py's injector does all of it at
once): NaN values under a stamp already stored or ahead of the stream, a message naming only
joints the monitor does not watch. And the timer's side: a silence is counted when the stream
comes back, STALE is said once per hop however often the timer runs, and the timer writes the
queue only when a stream left it waiting.
"""

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from model_fixtures import write_untrained_model

from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import encode_joint_states
from fault_monitor.robot_model import build_robot_model
from fault_monitor.ros.stamps import to_time
from fault_monitor.verdict import State
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

MS = 1_000_000
T0 = 2_000_000 * MS
CLEAN = ("out_of_order", "gaps", "dropped_samples", "restarts", "jumps_forward")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return load_model(write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt"))


@pytest.fixture(scope="module")
def streams():
    return ArmSimulator(SimConfig(seed=5)).run(600)


def make(model):
    return MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES), build_robot_model(None, JOINT_NAMES),
                           clock_ns=lambda: 0)


def message(stamp, names, position, velocity=(), effort=()):
    msg = JointState(name=list(names), position=[float(x) for x in position],
                     velocity=[float(x) for x in velocity], effort=[float(x) for x in effort])
    msg.header.stamp = to_time(stamp)
    return serialize_message(msg)


class Feed:
    """The simulator's two streams, sample by sample, with extra messages slipped in."""

    def __init__(self, pipeline, streams) -> None:
        self.p, self.s = pipeline, streams
        stamps = T0 + np.arange(streams.n) * MS
        self.states = encode_joint_states(JOINT_NAMES, stamps, streams["q_sensor"], streams["v_sensor"],
                                          streams["tau_meas"])
        self.commands = encode_joint_states(JOINT_NAMES, stamps, streams["q_ref"], streams["qd_ref"],
                                            streams["tau_cmd"])

    def run(self, rows, extra=None, arrival=lambda k: k * MS):
        for k in rows:
            self.p.add("joint_states", self.states[k], arrival(k))
            self.p.add("joint_commands", self.commands[k], arrival(k))
            if extra is not None and extra(k) is not None:
                self.p.add("joint_states", extra(k), arrival(k))
        self.p.flush()

    def nan_message(self, k, stamp):
        q = self.s["q_sensor"][k].copy()
        q[1] = np.nan
        return message(stamp, JOINT_NAMES, q, self.s["v_sensor"][k], self.s["tau_meas"][k])


def counters(p, stream="joint_states"):
    return p.streams[stream].counters


def test_nan_under_a_stamp_already_stored_counts_as_non_finite_not_as_a_duplicate(model, streams):
    p = make(model)
    feed = Feed(p, streams)
    feed.run(range(400), extra=lambda k: feed.nan_message(k - 20, T0 + (k - 20) * MS) if k == 300 else None)
    c = counters(p)
    assert c.rejected["non_finite"] == 1 and c.rejected["duplicate_stamp"] == 0
    assert all(getattr(c, name) == 0 for name in CLEAN)


def test_nan_ahead_of_the_stream_moves_neither_its_time_base_nor_its_order(model, streams):
    p = make(model)
    feed = Feed(p, streams)
    feed.run(range(400), extra=lambda k: feed.nan_message(k, T0 + (k + 30) * MS) if k == 300 else None)
    c = counters(p)
    assert c.rejected["non_finite"] == 1
    assert all(getattr(c, name) == 0 for name in CLEAN), c.as_dict()
    assert c.samples == 400 * len(JOINT_NAMES)


def test_a_message_naming_no_monitored_joint_is_counted_and_nothing_else(model, streams):
    gripper = message(T0 + 10 * MS, ["gripper_finger_joint"], [0.01], [0.0], [0.5])   # a stamp long past
    ahead = message(T0 + 330 * MS, ["gripper_finger_joint"], [0.01], [0.0], [0.5])    # and one ahead
    p = make(model)
    feed = Feed(p, streams)
    feed.run(range(400), extra=lambda k: {200: gripper, 300: ahead}.get(k))
    c = counters(p)
    assert c.unknown_joint_messages == 2 and c.missing_joint_messages == 2
    assert all(getattr(c, name) == 0 for name in CLEAN), c.as_dict()
    assert p.streams["joint_states"].newest == (T0 // MS) + 399
    assert sum(c.rejected.values()) == 0


def test_a_gripper_alone_on_the_topic_does_not_keep_the_arm_alive(model):
    p = make(model)
    p.add("joint_states", message(T0, ["gripper_finger_joint"], [0.01], [0.0], [0.5]), 1_000 * MS)
    stale = p.tick(1_100 * MS).hops
    assert stale and all(v.state is State.STALE for v in stale[0][1])


def test_a_silence_is_counted_when_the_stream_resumes(model, streams):
    p = make(model)
    feed = Feed(p, streams)
    # 5 s without a message between samples 299 and 300, stamps contiguous (a paused simulator)
    feed.run(range(600), arrival=lambda k: k * MS + (5_000 * MS if k >= 300 else 0))
    for stream in ("joint_states", "joint_commands"):
        c = counters(p, stream)
        assert c.stalls == 1 and c.longest_stall_s == pytest.approx(5.001, abs=0.002)
        assert c.gaps == 0 and c.dropped_samples == 0


def test_stale_is_said_once_per_hop_however_often_the_timer_runs(model, streams):
    p = make(model)
    Feed(p, streams).run(range(100))
    last = 99 * MS
    said = [len(p.tick(last + t * MS).hops) for t in range(0, 1000, 10)]   # a 10 ms timer for a second
    assert sum(said[:50]) == 0                        # silent for less than stale_timeout (0.5 s)
    assert said[50] == 1 and sum(said) == 10          # then one STALE per 50 ms hop


def test_the_timer_writes_only_what_waited_a_hop(model, streams):
    p = make(model)
    feed = Feed(p, streams)
    feed.run(range(120))
    for k in range(120, 130):
        p.add("joint_states", feed.states[k], k * MS)
    before = counters(p).messages
    p.tick(131 * MS)                                   # queued for 11 ms: left for the next boundary
    assert counters(p).messages == before
    p.tick(120 * MS + 50 * MS)                         # the oldest waited a hop: written
    assert counters(p).messages == before + 10
