"""Scores evaluate prints: the healthy windows called a fault, by where they are."""

import numpy as np


def test_healthy_claims_tell_a_healthy_arm_from_the_neighbours_of_a_fault():
    from fault_monitor.metrics import healthy_claims
    # episode 0: joint windows at start 0 (all healthy) and start 64 (joint 1 faulty, F2)
    truth = np.array([9, 9, 9, 1, 9, 9])
    predicted = np.array([9, 1, 9, 1, 1, 9])
    episode = np.array([0, 0, 0, 0, 0, 1])
    start = np.array([0, 0, 64, 64, 64, 64])
    claims = healthy_claims(truth, predicted, episode, start)
    assert claims == {"healthy_arm": {"windows": 3, "called_a_fault": 1},
                      "beside_a_fault": {"windows": 2, "called_a_fault": 1}}


def test_recall_text_prints_percent_and_a_dash_for_a_class_without_windows():
    from fault_monitor.metrics import recall_text

    assert recall_text({"F1": 0.98612, "F2": None, "F10": 1.0}) == "F1 98.6, F2 –, F10 100.0"
