"""The per-joint tracker: debounce, states, ambiguity and the offset latch, without any model."""

import math

import numpy as np

from fault_monitor.labels import get_label
from fault_monitor.observability import HIDDEN_MODES
from fault_monitor.pipeline.tracker import (JUMP_HOLD, JUMP_MEMORY_NS, LIMP_HOLD, MALFUNCTION_HOLD, NEIGHBOUR_HOLD,
                                            NEIGHBOUR_HOLD_NS, RECOVERY_NS, Tracker)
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
    decisions = []
    for i, c in enumerate(codes):
        stamp = (start + i) * 50 * MS
        tracker.note_jumps([jump if i == 0 else 0.0], stamp)
        decisions.append(tracker.classify_hop([(0, p_of(c), h)], commands, stamp)[0])
    return decisions


def test_debounce_needs_k_agreeing_confident_windows():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    d = feed(t, ["F6", "F6"], VISIBLE)
    assert d[-1].label is None and d[-1].state is State.CLASSIFIED
    d = feed(t, ["F6"], VISIBLE, start=2)
    assert d[0].label is get_label("F6") and d[0].since_ns == 100 * MS
    weak = t.classify_hop([(0, p_of("F1", 0.3), VISIBLE)], True, 150 * MS)[0]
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


def test_an_offset_claim_where_no_offset_of_the_fault_model_could_show_reads_as_its_healthy_twin():
    """bench_mismatch (the restart lead): healthy wrist3 joints called F2 where the offset cannot show."""
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    blind = hidden("sensor_offset", "sensor_offset_after_onset", "sensor_offset_largest")
    d = feed(t, ["F2"] * 10 + ["F8"] * 10, blind)
    assert all(x.label is get_label("F10") for x in d[3:10]) and d[-1].label is get_label("F6")
    assert d[0].raw is get_label("F2")                                # the window's own word stays visible
    d = feed(t, ["F2"] * 3, SHOULDER, start=20)                       # only the smallest offset hidden: labelled
    assert d[-1].label is get_label("F2")


def test_an_offset_claim_the_estimate_rules_out_reads_as_its_healthy_twin():
    """bench_mismatch (the restart lead at 5 %): a healthy upperArm called F2 for 5 hops, its estimate 0.13 deg."""
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    ruled_out = hidden("sensor_offset_ruled_out")
    d = feed(t, ["F2"] * 10 + ["F8"] * 10, ruled_out)
    assert all(x.label is get_label("F10") for x in d[3:10]) and d[-1].label is get_label("F6")
    assert d[0].raw is get_label("F2") and d[-1].ambiguous_with == ()   # the window's word stays; no twins
    assert feed(t, ["F1"] * 3, ruled_out, start=20)[-1].label is get_label("F1")   # gains are not offsets
    d = feed(t, ["F2"] * 3, VISIBLE, start=30)                                    # an estimate that allows it
    assert d[-1].label is get_label("F2")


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


def test_an_offset_claimed_without_an_onset_step_is_not_latched():
    """A healthy wrist3 read as F2 for a few windows (bench_mismatch, 5 %) stayed F2 for good through the latch."""
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    d = feed(t, ["F2", "F2", "F2"], SHOULDER)                       # no jump: the windows' word alone
    assert d[-1].label is get_label("F2") and not d[-1].latched
    d = feed(t, ["F10"] * 3, SHOULDER, start=3)
    assert d[-1].label is get_label("F10") and not d[-1].latched     # the windows took it back
    stepped = Tracker(1, debounce=3, confidence_threshold=0.6)        # the same windows after a step: an onset
    feed(stepped, ["F10"], SHOULDER, jump=JUMP)
    d = feed(stepped, ["F2", "F2", "F2"], SHOULDER, start=1)
    assert d[-1].label is get_label("F2") and d[-1].latched


def test_a_visible_offset_is_not_latched():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    d = feed(t, ["F2", "F2", "F2"], VISIBLE, jump=JUMP)
    assert d[-1].label is get_label("F2") and not d[-1].latched


def test_a_frozen_encoder_that_recovers_is_neither_claimed_nor_latched_as_an_offset():
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    assert feed(t, ["F3"] * 3, VISIBLE)[-1].label is get_label("F3")
    healed = feed(t, ["F10"] * 3, VISIBLE, start=3)[-1]         # healed: healthy at once (never held) ...
    assert healed.label is get_label("F10") and healed.held_by is None
    d = feed(t, ["F2"] * 3, ONSET, jump=JUMP, start=6)          # ... then the reading's catch-up jump
    assert d[-1].label is get_label("F10") and d[-1].held_by == 0 and not d[-1].latched
    d = feed(t, ["F10"] * 3, SHOULDER, start=9)                  # the jump has left the window
    assert d[-1].label is get_label("F10") and not d[-1].latched
    d = offset_onset_long_after("F3")                              # long after a malfunction: an onset again
    assert d.label is get_label("F2") and d.latched and d.held_by is None


def offset_onset_long_after(code):
    """Return the decision on an F2 onset 3.5 s after a `code` label ended (beyond RECOVERY_NS)."""
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    feed(t, [code] * 3, VISIBLE)
    feed(t, ["F10"] * 70, VISIBLE, start=3)
    return feed(t, ["F2"] * 3, ONSET, jump=JUMP, start=73)[-1]


def test_a_sensor_gain_that_ends_is_not_latched_as_an_offset():
    """faults_b, wrist3: a 0.85 gain cleared at 5.5 s steps the reading by (1 - lambda) q, an onset's look.

    A candidate model (the weights' moving average) said F2 for three hops after the clear, and the
    latch kept F2 on the healthy joint for the bag's last 18 s.
    """
    t = Tracker(1, debounce=3, confidence_threshold=0.6)
    assert feed(t, ["F1"] * 3, VISIBLE)[-1].label is get_label("F1")
    d = feed(t, ["F2"] * 3, ONSET, jump=JUMP, start=3)           # the gain ends: the reading steps
    assert d[-1].label is get_label("F2") and not d[-1].latched   # the windows' word, not an onset's latch
    d = feed(t, ["F10"] * 3, SHOULDER, start=6)                   # the step has left the window
    assert d[-1].label is get_label("F10") and not d[-1].latched
    d = offset_onset_long_after("F1")                               # long after a gain: an onset again
    assert d.label is get_label("F2") and d.latched


def feed_arm(tracker, codes_per_joint, start, jumps=None):
    """One hop per row of codes, every joint classified at once (classify_hop); returns the last hop's decisions.

    `jumps`: per joint the position jump of the first row's hop (default none).
    """
    decisions = []
    for i, codes in enumerate(codes_per_joint):
        stamp = (start + i) * 50 * MS
        tracker.note_jumps(jumps if i == 0 and jumps is not None else [0.0] * len(codes), stamp)
        decided = tracker.classify_hop([(j, p_of(c), VISIBLE) for j, c in enumerate(codes)], True, stamp)
        decisions = [decided[j] for j in range(len(codes))]
    return decisions


def test_a_held_claim_broken_by_one_unsure_window_keeps_its_first_window():
    """faults_b: wrist1's F2 (its own onset step) beside upperArm's F8, in runs broken by unsure windows.

    Each run of 0.4-1.4 s was young again, so held again, for the offset's whole 3.5 s.
    """
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    rows = [("F8", "F10")] * 3 + ([("F8", "F2")] * 8 + [("F8", "unsure")]) * 5
    labelled_at, held = None, 0
    for i, (first, second) in enumerate(rows):
        stamp = (3 + i) * 50 * MS
        t.note_jumps([JUMP, JUMP] if i == 0 else [0.0, 0.0], stamp)   # both onsets step their own reading
        p = p_of("F2", 0.4) if second == "unsure" else p_of(second)
        d = t.classify_hop([(0, p_of(first), VISIBLE), (1, p, VISIBLE)], True, stamp)[1]
        held += d.held_by == 0
        if labelled_at is None and d.label is get_label("F2"):
            labelled_at = stamp
    first_run = 6 * 50 * MS
    assert held > 0                                        # held while young, as before ...
    assert labelled_at is not None and labelled_at >= first_run + NEIGHBOUR_HOLD_NS   # ... counted from the first run
    assert labelled_at < first_run + NEIGHBOUR_HOLD_NS + 10 * 50 * MS
    # without a step of its own (a healthy neighbour's flicker under model error): held as before, throughout
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    for i, (first, second) in enumerate(rows):
        stamp = (3 + i) * 50 * MS
        t.note_jumps([JUMP, 0.0] if i == 0 else [0.0, 0.0], stamp)
        p = p_of("F2", 0.4) if second == "unsure" else p_of(second)
        assert t.classify_hop([(0, p_of(first), VISIBLE), (1, p, VISIBLE)], True, stamp)[1].label is not \
            get_label("F2")


def test_a_sensor_malfunction_holds_new_faults_on_every_joint_until_it_has_settled():
    """Demo, frozen wrist2 encoder healed at 55 s: the neighbours' windows said F2 and F1 for 0.35-1.35 s."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    d = feed_arm(t, [("F3", "F1")] * 10, start=3)                 # joint 1's windows disturbed meanwhile
    assert d[0].label is get_label("F3") and d[1].label is get_label("F10") and d[1].held_by == 0
    d = feed_arm(t, [("F10", "F1")] * 3, start=13)                # healed at hop 15 (stamp 750 ms)
    assert d[0].label is get_label("F10") and d[1].label is get_label("F10") and d[1].held_by == 0
    hold_end = 15 + RECOVERY_NS // (50 * MS)
    d = feed_arm(t, [("F10", "F1")] * (hold_end - 16), start=16)  # the last hop inside the hold
    assert d[1].label is get_label("F10") and d[1].held_by == 0
    d = feed_arm(t, [("F10", "F1")], start=hold_end)              # a fault that persists: labelled, late
    assert d[1].label is get_label("F1") and d[1].since_ns == hold_end * 50 * MS and d[1].held_by is None


def test_the_transient_of_a_sensor_malfunction_is_never_labelled_and_healthy_is_never_held():
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F4")] * 3, start=0)                     # joint 1 carries an actuator fault
    feed_arm(t, [("F3", "F4")] * 5, start=3)
    d = feed_arm(t, [("F3", "F10")] * 3, start=8)                 # its fault cleared during the malfunction
    assert d[1].label is get_label("F10") and d[1].held_by is None
    feed_arm(t, [("F10", "F2")] * 10, start=11)                   # the recovery's transient on joint 1 ...
    d = feed_arm(t, [("F10", "F10")] * 80, start=21)              # ... ends inside the hold: never said
    assert all(x.label is get_label("F10") for x in d)
    assert not any(x.held_by is not None for x in d)


def test_a_held_verdict_says_what_it_holds_and_why():
    v = JointVerdict("upperArm_joint", State.CLASSIFIED, get_label("F10"), get_label("F2"), 0.67, (), 0, 0, 0, 0.0,
                     held_by="wrist2_joint", held_because=MALFUNCTION_HOLD)
    assert v.level is Level.OK and v.message == "F10 healthy (F2 held: wrist2_joint had a sensor malfunction)"


def test_a_sensor_only_claim_beside_a_labelled_sensor_fault_must_persist():
    """bench_monitor: the estimator shared a sensor fault with a neighbour for 300-950 ms after debounce."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    d = feed_arm(t, [("F1", "F10")] * 3, start=3)                 # joint 0: a sensor gain, labelled
    assert d[0].label is get_label("F1")
    d = feed_arm(t, [("F1", "F2")] * 10, start=6)                 # the neighbour's windows say F2 for 0.5 s
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == NEIGHBOUR_HOLD
    d = feed_arm(t, [("F1", "F10")] * 3, start=16)                # ... then healthy again: never claimed
    assert d[1].label is get_label("F10")
    steps = NEIGHBOUR_HOLD_NS // (50 * MS)
    d = feed_arm(t, [("F1", "F2")] * (2 * steps), start=19)       # a persisting F2 without a step of its own:
    assert d[1].label is get_label("F10") and d[1].held_by == 0   # held while joint 0's label explains it ...
    d = feed_arm(t, [("F10", "F2")] * 3, start=19 + 2 * steps)    # ... and labelled once that label has ended
    assert d[0].label is get_label("F10") and d[1].label is get_label("F2") and d[1].held_by is None


def test_a_sensor_only_claim_beside_a_limp_actuator_is_held_unless_its_reading_stepped():
    """bench_monitor (a candidate with the estimator's restart): a shoulder F1 1.3 s into a foreArm F7."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    d = feed_arm(t, [("F7", "F10")] * 3, start=3)                 # joint 0: a limp actuator, labelled
    assert d[0].label is get_label("F7")
    d = feed_arm(t, [("F7", "F1")] * 60, start=6)                 # 3 s of sensor-gain claims beside it
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == LIMP_HOLD
    d = feed_arm(t, [("F7", "F4")] * 3, start=66)                 # an actuator claim is not held by it
    assert d[1].label is get_label("F4") and d[1].held_by is None
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F7", "F10")] * 3, start=3)
    d = feed_arm(t, [("F7", "F2")] * 3, start=6, jumps=[0.0, JUMP])   # its own step: a sensor fault of its own
    assert d[1].label is get_label("F2") and d[1].held_by is None


def test_a_persisting_claim_with_its_own_step_is_labelled_after_the_hold():
    """A second sensor fault beside a labelled one: its reading stepped, so the neighbour cannot explain it."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F1", "F10")] * 3, start=3)                     # joint 0: a sensor gain, labelled
    steps = NEIGHBOUR_HOLD_NS // (50 * MS)
    d = feed_arm(t, [("F1", "F2")] * steps, start=6, jumps=[0.0, JUMP])   # joint 1's offset, with its step
    assert d[1].label is get_label("F10") and d[1].held_by == 0
    d = feed_arm(t, [("F1", "F2")], start=6 + steps)              # labelled when it has lasted the hold
    assert d[1].label is get_label("F2") and d[1].held_by is None


def test_a_neighbours_claim_that_outlasts_the_hold_stays_held_while_the_sensor_fault_is_labelled():
    """bench_monitor at alpha 0.25: wrist1 F1 labelled.

    foreArm's windows said F2 for 1.5 s at 0.8-0.96 and it was labelled 3.4 s after the onset (likewise
    wrist1 beside a wrist2 F9, beside a foreArm F2).
    """
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F1", "F10")] * 3, start=3, jumps=[JUMP, 0.0])  # joint 0's onset step and label
    d = feed_arm(t, [("F1", "F2")] * 60, start=6)                 # 3 s of claims on the neighbour
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == NEIGHBOUR_HOLD


def test_a_claim_begun_before_the_faulty_joints_evidence_stays_held_by_its_step_while_it_is_labelled():
    """bench_monitor at alpha 0.25: wrist1's F2 windows began 50 ms before foreArm's, whose reading stepped.

    wrist1 was labelled 1.6 s after the onset, when the jump hold had run out.
    """
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F10", "F2")], start=3, jumps=[JUMP, 0.0])      # joint 0 steps, joint 1's windows begin
    d = feed_arm(t, [("F2", "F2")] * 60, start=4)                 # both claim; only joint 0 stepped
    assert d[0].label is get_label("F2")
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == JUMP_HOLD
    d = feed_arm(t, [("F10", "F2")] * 3, start=64)                # joint 0 healthy again: nothing explains it
    assert d[1].label is get_label("F2") and d[1].held_by is None


def test_a_sensor_malfunction_agreed_at_the_same_hop_holds_the_neighbours_claim_whatever_the_order():
    """bench_monitor: shoulder F1 labelled at the hop upperArm's frozen encoder was (both windows since 100 ms)."""
    for faulty in (0, 1):
        t = Tracker(2, debounce=3, confidence_threshold=0.6)
        feed_arm(t, [("F10", "F10")] * 3, start=0)
        codes = ("F3", "F1") if faulty == 0 else ("F1", "F3")
        d = feed_arm(t, [codes] * 3, start=3)
        assert d[faulty].label is get_label("F3")
        assert d[1 - faulty].label is get_label("F10") and d[1 - faulty].held_because == MALFUNCTION_HOLD


def test_two_sensor_malfunctions_agreed_at_the_same_hop_do_not_hold_each_other():
    """A pending malfunction holds only other kinds of claim: two would otherwise wait on each other forever."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    d = feed_arm(t, [("F3", "F3")] * 3, start=0)
    assert d[0].label is get_label("F3") and d[0].held_by is None
    assert d[1].held_by == 0 and d[1].held_because == MALFUNCTION_HOLD   # by the labelled one, as before


def test_a_neighbour_claim_begun_after_the_faulty_joints_evidence_but_before_its_label_is_held():
    """bench_monitor: upperArm F1 labelled at 235 ms, its windows since 107 ms; foreArm's F2 windows from 207 ms."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    d = feed_arm(t, [("F1", "F10"), ("F1", "F10"), ("F1", "F2")], start=3)   # joint 1 begins one hop later
    assert d[0].label is get_label("F1") and d[1].label is get_label("F10")
    d = feed_arm(t, [("F1", "F2")] * 2, start=6)                             # joint 1 agrees 3 windows: held
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == NEIGHBOUR_HOLD


def test_a_faulty_joints_label_that_lapses_and_returns_is_one_fault_for_the_hold():
    """bench_monitor: foreArm F2 labelled, lapsed for 300 ms, back; wrist2's F1 windows began before the lapse."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F2", "F10")] * 3, start=3)                                # joint 0 labelled F2 at hop 5
    feed_arm(t, [("F10", "F1")] * 3, start=6)                                # its windows lapse: F10 at hop 8
    d = feed_arm(t, [("F2", "F1")] * 3, start=9)                             # and come back, labelled at hop 11
    assert d[0].label is get_label("F2")
    assert d[1].label is get_label("F10") and d[1].held_by == 0, "joint 1's claim began while joint 0 was labelled"


def test_a_neighbour_label_that_lapsed_before_the_claim_began_holds_nothing():
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F2", "F10")] * 3, start=3)                                # joint 0 labelled F2
    d = feed_arm(t, [("F10", "F10")] * 3, start=6)                           # ... and healthy again
    assert d[0].label is get_label("F10")
    d = feed_arm(t, [("F10", "F2")] * 3, start=9)                            # a later claim is joint 1's own
    assert d[1].label is get_label("F2") and d[1].held_by is None


def test_a_claim_begun_with_the_faulty_joints_own_but_without_its_jump_is_held():
    """bench_monitor: wrist1 gain 0.806, its reading stepped by -6.8 deg at the onset.

    upperArm's windows said F1 at the same hop as wrist1's (no timing tells them apart) and upperArm was
    labelled for 650 ms.
    """
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    d = feed_arm(t, [("F10", "F10")], start=3, jumps=[-math.radians(6.8), 0.0])   # joint 0's onset step
    d = feed_arm(t, [("F1", "F1")] * 3, start=4)                                  # both agree from one hop
    assert d[0].label is get_label("F1") and d[0].held_by is None
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == JUMP_HOLD
    d = feed_arm(t, [("F1", "F1")] * 10 + [("F1", "F10")] * 3, start=7)           # 650 ms, then healthy
    assert d[1].label is get_label("F10")
    steps = NEIGHBOUR_HOLD_NS // (50 * MS)
    d = feed_arm(t, [("F1", "F1")] * (steps + 1), start=20)                       # a claim that persists,
    assert d[1].label is get_label("F10") and d[1].held_by == 0                     # still without a step
    d = feed_arm(t, [("F10", "F1")] * 3, start=21 + steps)                        # joint 0 healthy: labelled
    assert d[1].label is get_label("F1") and d[1].held_by is None


def test_a_claim_after_the_faulty_joints_label_lapsed_is_held_by_its_jump():
    """bench_monitor: foreArm offset 2.8 deg (its step at the onset), labelled, lapsed.

    upperArm's windows said F2 2.9 s after the onset for 550 ms: the label-based hold had nothing left to
    hold it with.
    """
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F2", "F10")] * 20, start=3, jumps=[math.radians(2.8), 0.0])
    feed_arm(t, [("F10", "F10")] * 35, start=23)                  # the label lapses for 1.75 s
    d = feed_arm(t, [("F10", "F2")] * 11, start=58)
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == JUMP_HOLD


def test_a_joint_whose_own_reading_jumped_is_not_held_by_anothers_jump():
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F2", "F10")] * 3, start=3, jumps=[JUMP, 0.0])
    d = feed_arm(t, [("F10", "F10")] * 10, start=6)
    d = feed_arm(t, [("F10", "F2")] * 3, start=16, jumps=[0.0, -JUMP])   # a second offset, with its own step
    assert d[1].label is get_label("F2") and d[1].held_by is None


def test_the_joints_order_in_a_hop_does_not_decide_the_jump_hold():
    """With debounce 1 a claim is decided in the hop it begins.

    Joint 1's jump of that hop was once noted only after joint 0's claim had been decided (the hold then
    depended on which joint stepped).
    """
    for stepping in (0, 1):
        t = Tracker(2, debounce=1, confidence_threshold=0.6)
        feed_arm(t, [("F10", "F10")] * 3, start=0)
        jumps = [JUMP if j == stepping else 0.0 for j in range(2)]
        d = feed_arm(t, [("F2", "F2")], start=3, jumps=jumps)
        assert d[stepping].label is get_label("F2") and d[stepping].held_by is None
        assert d[1 - stepping].label is get_label("F10") and d[1 - stepping].held_by == stepping


def test_a_later_jump_of_the_faulty_joint_keeps_its_earlier_one_in_mind():
    """Only the latest jump was kept: a second step on the faulty joint (after the claim began) dropped the hold."""
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")] * 3, start=0)
    feed_arm(t, [("F10", "F10")], start=3, jumps=[JUMP, 0.0])         # joint 0's onset step, its label unchanged
    feed_arm(t, [("F10", "F2")], start=4)                             # joint 1's claim begins
    d = feed_arm(t, [("F10", "F2")] * 3, start=5, jumps=[-JUMP / 4, 0.0])   # joint 0 steps again
    assert d[1].label is get_label("F10") and d[1].held_by == 0 and d[1].held_because == JUMP_HOLD


def test_a_jump_older_than_the_memory_holds_nothing():
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F10", "F10")], start=0, jumps=[JUMP, 0.0])
    start = JUMP_MEMORY_NS // (50 * MS)
    d = feed_arm(t, [("F10", "F1")] * 3, start=start)
    assert d[1].label is get_label("F1") and d[1].held_by is None


def test_an_actuator_fault_beside_a_sensor_fault_is_not_held():
    t = Tracker(2, debounce=3, confidence_threshold=0.6)
    feed_arm(t, [("F2", "F10")] * 3, start=0)
    d = feed_arm(t, [("F2", "F6")] * 3, start=3)                  # r_a isolates actuator faults per joint
    assert d[0].label is get_label("F2") and d[1].label is get_label("F6") and d[1].held_by is None


def test_fault_label_carries_the_hold_as_an_appended_value():
    from fault_monitor.ros.fault_label import FAULT_LABEL_KEYS, status_values, verdict_status

    held = JointVerdict("upperArm_joint", State.CLASSIFIED, get_label("F10"), get_label("F1"), 0.8, (), 0, 0, 0, 0.0,
                        held_by="shoulder_joint", held_because=NEIGHBOUR_HOLD)
    values = status_values(verdict_status(held, "aubo_i3"))
    assert FAULT_LABEL_KEYS[-1] == "held_by" and values["held_by"] == "shoulder_joint" and values["raw_label"] == "F1"
    free = JointVerdict("upperArm_joint", State.CLASSIFIED, get_label("F10"), get_label("F10"), 0.9, (), 0, 0, 0, 0.0)
    assert status_values(verdict_status(free, "aubo_i3"))["held_by"] == ""
