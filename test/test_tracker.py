"""The per-joint tracker: debounce, states, ambiguity and the offset latch, without any model."""

import math

import numpy as np

from fault_monitor.labels import get_label
from fault_monitor.observability import HIDDEN_MODES
from fault_monitor.pipeline.tracker import Tracker
from fault_monitor.verdict import JointVerdict, Level, State

MS = 1_000_000
MODE = {name: i for i, name in enumerate(HIDDEN_MODES)}
JUMP = math.radians(2.0)


def p_of(code, confidence=0.9):
    p = np.full(10, (1 - confidence) / 9)
    p[get_label(code).index] = confidence
    return p


def hidden(*names):
    out = np.zeros(len(HIDDEN_MODES), dtype=bool)
    for name in names:
        out[MODE[name]] = True
    return out


VISIBLE = hidden()
SHOULDER = hidden("sensor_offset", "sensor_offset_after_onset")   # an offset on shoulder_joint, onset passed
ONSET = hidden("sensor_offset_after_onset")                        # the onset inside the window


def feed(tracker, codes, h, jump=0.0, commands=True, start=0):
    return [tracker.classified(0, p_of(c), h, commands, jump if i == 0 else 0.0, (start + i) * 50 * MS)
            for i, c in enumerate(codes)]


def test_debounce_needs_k_agreeing_confident_windows():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    d = feed(t, ["F6", "F6"], VISIBLE)
    assert d[-1].label is None and d[-1].state is State.CLASSIFIED
    d = feed(t, ["F6"], VISIBLE, start=2)
    assert d[0].label is get_label("F6") and d[0].since_ns == 100 * MS
    weak = t.classified(0, p_of("F1", 0.3), VISIBLE, True, 0.0, 150 * MS)
    assert weak.state is State.LOW_CONFIDENCE and weak.label is get_label("F6") and weak.raw is get_label("F1")


def test_ambiguity_follows_the_latest_window():
    t = Tracker(1, debounce=1, confidence_threshold=0.6)
    d = feed(t, ["F6"], SHOULDER)[-1]
    assert [x.code for x in d.ambiguous_with] == ["F8"]
    d = feed(t, ["F6"], VISIBLE)[-1]
    assert d.ambiguous_with == ()
    assert feed(t, ["F10"], SHOULDER)[-1].ambiguous_with == ()   # never on the healthy label


def test_without_commands_the_state_says_sensor_only():
    t = Tracker(1, debounce=1, confidence_threshold=0.6)
    d = feed(t, ["F1"], hidden("actuator"), commands=False)[-1]
    assert d.state is State.SENSOR_ONLY
    verdict = JointVerdict("shoulder_joint", d.state, d.label, d.raw, d.confidence, (), 0, 0, 0, 0.0)
    assert verdict.level is Level.ERROR and "actuator not assessed" in verdict.message
    healthy = JointVerdict("shoulder_joint", State.SENSOR_ONLY, get_label("F10"), None, 0.9, (), 0, 0, 0, 0.0)
    assert healthy.level is Level.WARN and healthy.message.startswith("sensor healthy")


def test_an_offset_seen_at_its_onset_is_latched_where_it_then_hides():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    d = feed(t, ["F2", "F2", "F2"], ONSET, jump=JUMP)
    assert d[-1].label is get_label("F2") and d[-1].latched
    d = feed(t, ["F10"] * 20, SHOULDER, start=3)                    # the onset has left the window
    assert all(x.label is get_label("F2") and x.latched for x in d)


def test_the_latch_clears_when_the_offset_goes_away():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    feed(t, ["F2", "F2", "F2"], ONSET, jump=JUMP)
    feed(t, ["F10"] * 5, SHOULDER, start=3)
    d = feed(t, ["F10"] * 4, ONSET, jump=-JUMP, start=8)             # the step back
    assert not d[-1].latched and d[-1].label is get_label("F10")


def test_the_latch_clears_on_another_fault_and_on_request():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    feed(t, ["F2", "F2", "F2"], ONSET, jump=JUMP)
    d = feed(t, ["F7"] * 3, SHOULDER, start=3)
    assert d[-1].label is get_label("F7") and not d[-1].latched
    t2 = Tracker(1, debounce=3, confidence_threshold=0.6)
    feed(t2, ["F2", "F2", "F2"], ONSET, jump=JUMP)
    assert t2.clear_latches() == 1
    assert not feed(t2, ["F10"], SHOULDER, start=3)[-1].latched


def test_a_visible_offset_is_not_latched():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    d = feed(t, ["F2", "F2", "F2"], VISIBLE, jump=JUMP)
    assert d[-1].label is get_label("F2") and not d[-1].latched


def test_a_frozen_encoder_that_recovers_is_not_latched_as_an_offset():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    assert feed(t, ["F3"] * 3, VISIBLE)[-1].label is get_label("F3")
    feed(t, ["F10"] * 3, VISIBLE, start=3)                       # healed: briefly healthy ...
    d = feed(t, ["F2"] * 3, ONSET, jump=JUMP, start=6)          # ... then the reading's catch-up jump
    assert d[-1].label is get_label("F2") and not d[-1].latched
    d = feed(t, ["F10"] * 3, SHOULDER, start=9)                  # the jump has left the window
    assert d[-1].label is get_label("F10") and not d[-1].latched
    later = Tracker(1, debounce=3, confidence_threshold=0.6)     # long after a malfunction: an onset again
    feed(later, ["F3"] * 3, VISIBLE)
    feed(later, ["F10"] * 60, VISIBLE, start=3)
    assert feed(later, ["F2"] * 3, ONSET, jump=JUMP, start=63)[-1].latched
