"""A subscription that DDS matched with a publisher but feeds nothing: subscribe it again.

Fast DDS can leave a reader matched and unfed: a monitor restarted after its predecessor was
SIGKILLed received no /joint_states for 180 s while sim_joint published (test_process_faults,
about one run in six under load; eProsima/Fast-DDS#5469 and #5053 describe it, open upstream).
The monitor then says so on /diagnostics ("1 publisher(s) matched, nothing delivered") and
subscribes the stream again, a new reader the writer has to match afresh, after `after_s`
without a message, then twice as long after each attempt that brought nothing (at most
`max_s`): a publisher that is matched but silent on purpose (a controller that commands
nothing) costs one new subscription a minute. In the one reproduction since (2026-12-25), five
new readers over 135 s were not fed either: the stuck side there was the writer's, as #5469
reports, so the new subscription is a cheap attempt and the diagnostic is what tells a user to
look at the publisher. A plain class: the node wires it to a 1 s timer, tests need no spinning.
"""

from __future__ import annotations

DEFAULT_AFTER_S = 5.0
MAX_WAIT_S = 60.0


class InputStall:
    """One input stream's watch for matched publishers that deliver nothing."""

    def __init__(self, after_s: float = DEFAULT_AFTER_S, max_s: float = MAX_WAIT_S) -> None:
        if not (after_s > 0 and max_s >= after_s):
            raise ValueError(f"input stall: after_s must be > 0 and max_s >= after_s, got {after_s}, {max_s}")
        self.after_ns = int(after_s * 1e9)
        self.max_ns = int(max_s * 1e9)
        self.wait_ns = self.after_ns
        self.silent_since_ns: int | None = None   # first check with a matched publisher and no new message
        self.messages = 0                         # the stream's message count at the last check
        self.publishers = 0                       # matched publishers at the last check
        self.resubscriptions = 0                  # subscribed again because nothing arrived

    def due(self, messages: int, publishers: int, now_ns: int) -> bool:
        """Take the stream's message count and matched publishers; return True when it should be subscribed again."""
        self.publishers = int(publishers)
        if messages != self.messages:      # something arrives: delivery works
            self.messages = messages
            self.silent_since_ns, self.wait_ns = None, self.after_ns
            return False
        if self.publishers <= 0:           # nobody to hear from: not a delivery problem
            self.silent_since_ns = None
            return False
        if self.silent_since_ns is None:
            self.silent_since_ns = now_ns
            return False
        if now_ns - self.silent_since_ns < self.wait_ns:
            return False
        self.resubscriptions += 1
        self.silent_since_ns = None        # the wait starts again once the new reader is matched
        self.wait_ns = min(2 * self.wait_ns, self.max_ns)
        return True

    def describe(self) -> str:
        """Return what /diagnostics adds to "no messages" ('' when no publisher is matched)."""
        if not self.publishers:
            return ""
        again = f"; subscribed again {self.resubscriptions} time(s)" if self.resubscriptions else ""
        return f"{self.publishers} publisher(s) matched, nothing delivered{again}"
