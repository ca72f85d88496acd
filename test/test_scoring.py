"""Detections, delays, false alarms and accuracy of a label stream against the truth."""

import pytest

from fault_monitor.labels import HEALTHY, get_label
from fault_monitor.scoring import Scorer

S = 1_000_000_000
F6, F8 = get_label("F6"), get_label("F8")


def hops(scorer, joint, start_s, end_s, label, hop_ms=50):
    t = int(start_s * S)
    while t < int(end_s * S):
        scorer.add_prediction(joint, t, label)
        t += hop_ms * 1_000_000


def test_detection_delay_and_no_false_alarm():
    sc = Scorer(settle_ms=1500)
    sc.add_truth("j1", 0, HEALTHY)
    sc.add_truth("j1", 5 * S, F6)
    sc.add_truth("j1", 10 * S, HEALTHY)
    hops(sc, "j1", 0, 5.4, HEALTHY)
    hops(sc, "j1", 5.4, 10.6, F6)      # detected 400 ms after onset, lags the clearing by 600 ms
    hops(sc, "j1", 10.6, 15, HEALTHY)
    r = sc.report()
    assert len(r.events) == 1 and r.events[0].detected
    assert r.events[0].delay_ms == pytest.approx(400)
    assert (r.events[0].first_label, r.events[0].first_label_ms) == ("F6", pytest.approx(400))
    assert r.false_alarms == []
    assert r.accuracy == 1.0  # the lag falls inside the settling time


def test_wrong_label_is_not_a_detection_and_a_settled_wrong_change_is_a_false_alarm():
    sc = Scorer(settle_ms=1000)
    sc.add_truth("j1", 0, HEALTHY)
    sc.add_truth("j1", 2 * S, F6)
    hops(sc, "j1", 0, 2.3, HEALTHY)
    hops(sc, "j1", 2.3, 6, F8)
    hops(sc, "j2", 0, 6, HEALTHY)
    sc.add_truth("j2", 0, HEALTHY)
    sc.add_prediction("j2", int(4 * S), F6)  # a fault on a healthy joint
    sc.add_prediction("j2", int(4.05 * S), HEALTHY)
    r = sc.report()
    assert not r.events[0].detected and r.events[0].first_label == "F8"
    assert r.events[0].first_label_ms == pytest.approx(300)   # flagged 300 ms after the onset, as another fault
    assert [(fa.joint, fa.predicted) for fa in r.false_alarms] == [("j2", "F6")]
    assert r.accuracy < 1.0


def test_repeated_truth_messages_do_not_split_events():
    sc = Scorer()
    for t in range(0, 10):
        sc.add_truth("j", t * S, F6 if t >= 3 else HEALTHY)
    assert [e.onset_ns for e in sc.report().events] == [3 * S]


def test_truth_from_a_per_sample_label_array():
    import numpy as np

    ms = 1_000_000
    stamps = np.arange(10, dtype=np.int64) * ms
    ids = np.array([10, 10, 10, 6, 6, 6, 10, 10, 8, 8])  # class ids: F10, F6, F10, F8
    sc = Scorer()
    sc.add_truth_series("j1", stamps, ids)
    assert sc.truth["j1"] == [(0, HEALTHY), (3 * ms, F6), (6 * ms, HEALTHY), (8 * ms, F8)]
