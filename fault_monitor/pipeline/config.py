"""The pipeline's settings, checked once: what the node's parameters and replay's options set."""

from __future__ import annotations

import math
from dataclasses import dataclass

SAMPLE_PERIOD_NS = 1_000_000
STREAMS = ("joint_states", "joint_commands")


@dataclass(frozen=True)
class PipelineConfig:
    joints: tuple[str, ...]
    hop: int = 50                        # samples (ms of sensor time) between classifications
    debounce: int = 3                    # consecutive agreeing confident windows to change the label
    confidence_threshold: float = 0.6    # below: WARN, and the window does not count for debounce
    stale_timeout_s: float = 0.5         # no /joint_states for this long (wall clock): STALE
    reference_timeout_s: float = 0.5     # commands this far behind the states (sensor time): sensor-side only
    jump_tolerance_s: float = 1.0        # stamps jumping further (either way) start a new time base
    slack: int = 4096                    # samples kept beyond N1 (late, out-of-order samples; blocks)
    # messages queued per stream before they are written; hop boundaries flush first. A write's cost
    # is mostly fixed: at 25 every 50 ms hop took five writes, at 100 three.
    queue_limit: int = 100
    threads: int = 1                     # inference threads: 1 online (beside the robot), more for replay

    def __post_init__(self) -> None:
        if not self.joints:
            raise ValueError("joints: at least one joint to monitor")
        if len(set(self.joints)) != len(self.joints) or not all(self.joints):
            raise ValueError(f"joints: distinct non-empty names needed, got {list(self.joints)}")
        if not (1 <= self.hop <= 10_000 and 1 <= self.debounce <= 1000 and 1 <= self.queue_limit <= 100_000):
            raise ValueError("hop must lie in 1..10000, debounce in 1..1000, queue_limit in 1..100000")
        if not 0.0 <= self.confidence_threshold <= 1.0:
            raise ValueError("confidence_threshold must lie in [0, 1]")
        for name in ("stale_timeout_s", "reference_timeout_s", "jump_tolerance_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= 3600):
                raise ValueError(f"{name} must be finite and in (0, 3600] s, got {value}")
        if not (64 <= self.slack <= 1 << 20 and 1 <= self.threads <= 64):
            raise ValueError("slack must lie in 64..2^20 samples and threads in 1..64")

    @property
    def jump_tolerance(self) -> int:
        """Samples a stamp may move from the newest one before it is a new time base."""
        return int(round(self.jump_tolerance_s * 1000))
