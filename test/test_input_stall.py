"""InputStall: when a stream with a matched publisher that delivers nothing is subscribed again."""

import pytest

from fault_monitor.ros.input_stall import InputStall

S = 1_000_000_000


def test_a_matched_silent_publisher_is_subscribed_again_after_the_wait_then_twice_as_late():
    stall = InputStall(after_s=5.0, max_s=12.0)
    assert not stall.due(0, 1, 0)                     # the silence starts being timed
    assert not stall.due(0, 1, int(4.9 * S))
    assert stall.due(0, 1, 5 * S) and stall.resubscriptions == 1
    assert not stall.due(0, 1, 6 * S)                 # the new reader: timed afresh ...
    assert not stall.due(0, 1, 15 * S)                # ... for 10 s now
    assert stall.due(0, 1, 16 * S) and stall.resubscriptions == 2
    assert stall.wait_ns == 12 * S                    # at most max_s
    assert stall.describe() == "1 publisher(s) matched, nothing delivered; subscribed again 2 time(s)"


def test_messages_or_no_publisher_never_make_it_due_and_a_message_resets_the_wait():
    stall = InputStall(after_s=1.0)
    for k in range(100):                              # data flowing: every check sees a new count
        assert not stall.due(k + 1, 1, k * S)
    assert not stall.due(100, 0, 200 * S) and not stall.due(100, 0, 300 * S)   # nobody publishes
    assert stall.describe() == ""
    assert not stall.due(100, 2, 301 * S)
    assert stall.due(100, 2, 302 * S) and stall.wait_ns == 2 * S
    assert not stall.due(101, 2, 303 * S) and stall.wait_ns == 1 * S          # delivery works again
    assert stall.describe() == "2 publisher(s) matched, nothing delivered; subscribed again 1 time(s)"


@pytest.mark.parametrize("after_s, max_s", [(0.0, 60.0), (-1.0, 60.0), (10.0, 5.0), (float("nan"), 60.0)])
def test_bad_waits_are_refused(after_s, max_s):
    with pytest.raises(ValueError, match="after_s must be > 0 and max_s >= after_s"):
        InputStall(after_s, max_s)
