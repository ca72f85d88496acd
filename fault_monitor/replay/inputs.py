"""What each input stream of a bag IS: measured rate, joints, effort, compared with what the model expects.

The monitor does not resample: samples are indexed by their stamps at the model's 1 ms
period, so a 224 Hz stream never fills a window, and the report has to say that plainly
rather than list thousands of "gaps". `StreamProfile` looks at every message that the
vectorised JointState decoder reads (fault_monitor.bag.joint_states: runs of one byte
layout, decoded in blocks of BLOCK messages, so the cost per message is a list append):
  - the rate from the stamps: the median interval between consecutive stamps (intervals
    counted in 1 us bins, so memory stays bounded on a day-long bag), not from gap counts;
  - the joint-name lists and their lengths;
  - whether effort is present and whether it is zero in every message.
`stream_notes` turns a profile into the plain sentences of the report.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from fault_monitor.bag.joint_states import decode_run, parse_layout
from fault_monitor.pipeline import SAMPLE_PERIOD_NS

BLOCK = 1000
MODEL_RATE_HZ = 1e9 / SAMPLE_PERIOD_NS
RATE_TOLERANCE = 0.1          # a rate within 10 % of the model's is the model's (as /diagnostics says)
CONTINUOUS_US = 1_000_000     # intervals up to 1 s count as data time; longer ones are holes or jumps
MAX_NAME_LISTS = 16


@dataclass
class StreamProfile:
    topic: str
    messages: int = 0
    profiled: int = 0                            # messages the vectorised decoder read
    intervals_us: Counter = field(default_factory=Counter)
    name_lists: Counter = field(default_factory=Counter)
    effort_messages: int = 0
    effort_nonzero: bool = False
    _pending: list[bytes] = field(default_factory=list, repr=False)
    _last_stamp: int | None = field(default=None, repr=False)

    def add(self, data: bytes) -> None:
        self.messages += 1
        self._pending.append(data)
        if len(self._pending) >= BLOCK:
            self.finish()

    def finish(self) -> None:
        """Profile what is pending (called at every BLOCK and once at the end)."""
        datas, self._pending = self._pending, []
        i = 0
        while i < len(datas):
            layout = parse_layout(datas[i])
            block, n = decode_run(datas[i:i + BLOCK], layout) if layout is not None else (None, 0)
            if not n:
                i += 1
                continue
            self._block(block.names, block.stamps_ns, block.effort)
            i += n

    def _block(self, names: tuple[str, ...], stamps: np.ndarray, effort: np.ndarray) -> None:
        self.profiled += stamps.size
        if len(self.name_lists) < MAX_NAME_LISTS or names in self.name_lists:
            self.name_lists[names] += stamps.size
        if effort.shape[1]:
            self.effort_messages += stamps.size
            self.effort_nonzero = self.effort_nonzero or bool(np.any(effort != 0))
        if self._last_stamp is None:
            current, previous = stamps[1:], stamps[:-1]
        else:
            current, previous = stamps, np.concatenate(([self._last_stamp], stamps[:-1]))
        intervals = (current - previous) // 1000
        intervals = intervals[intervals > 0]        # repeats and out-of-order stamps say nothing of the rate
        if intervals.size:
            values, counts = np.unique(intervals, return_counts=True)
            self.intervals_us.update(dict(zip(values.tolist(), counts.tolist())))
        self._last_stamp = int(stamps[-1])

    # -- what the profile says -------------------------------------------------------------
    @property
    def median_interval_ms(self) -> float | None:
        total = sum(self.intervals_us.values())
        if not total:
            return None
        seen = 0
        for value in sorted(self.intervals_us):
            seen += self.intervals_us[value]
            if 2 * seen >= total:
                return value / 1000.0
        return None

    @property
    def rate_hz(self) -> float | None:
        median = self.median_interval_ms
        return 1000.0 / median if median else None

    @property
    def data_seconds(self) -> float:
        """Seconds covered by intervals up to 1 s: holes and time jumps are not data."""
        return sum(v * n for v, n in self.intervals_us.items() if v <= CONTINUOUS_US) / 1e6

    def joints_seen(self) -> list[str]:
        seen: dict[str, None] = {}
        for names in self.name_lists:
            seen.update(dict.fromkeys(names))
        return list(seen)

    def to_dict(self) -> dict:
        rate = self.rate_hz
        return {"topic": self.topic, "messages": self.messages, "profiled": self.profiled,
                "measured_rate_hz": round(rate, 2) if rate else None,
                "median_interval_ms": self.median_interval_ms, "model_rate_hz": MODEL_RATE_HZ,
                "rate_matches_model": rate_matches(rate), "data_seconds": round(self.data_seconds, 3),
                "joint_counts": sorted({len(n) for n in self.name_lists}), "joints": self.joints_seen(),
                "effort_messages": self.effort_messages, "effort_all_zero": bool(self.effort_messages)
                and not self.effort_nonzero}


def rate_matches(rate_hz: float | None) -> bool | None:
    if rate_hz is None:
        return None
    return abs(rate_hz - MODEL_RATE_HZ) <= RATE_TOLERANCE * MODEL_RATE_HZ


def stream_notes(stream: str, profile: dict, monitored: tuple[str, ...], joint_map: dict[str, str]) -> list[str]:
    """Plain sentences about one stream: rate, joints, effort (empty when all is as the model expects)."""
    topic = profile["topic"]
    notes = []
    rate = profile["measured_rate_hz"]
    if rate is not None and not profile["rate_matches_model"]:
        notes.append(f"{topic} runs at {rate:.0f} Hz (median stamp interval {profile['median_interval_ms']:g} ms); "
                     f"the model needs {MODEL_RATE_HZ:.0f} Hz. The monitor does not resample: samples are placed "
                     "by stamp on a 1 ms grid, so its windows do not fill and no label can come from this stream")
    named = [joint_map.get(n, n) for n in profile["joints"]]
    foreign = [n for n in named if n not in monitored]
    if foreign:
        notes.append(f"{topic} carries joints the model does not know: {', '.join(foreign)} (ignored)")
    missing = [n for n in monitored if n not in named]
    if missing and profile["profiled"]:
        notes.append(f"{topic} lacks monitored joint(s) {', '.join(missing)}: the model reads every joint's window, "
                     f"so no window is complete" + ("" if joint_map else "; map names with --joint-map BAG:=MONITORED"))
    counts = profile["joint_counts"]
    if counts and counts != [len(monitored)]:
        notes.append(f"{topic} messages carry {', '.join(map(str, counts))} joint(s); the model has {len(monitored)}")
    if profile["effort_all_zero"]:
        what = "measured torque" if stream == "joint_states" else "commanded torque"
        notes.append(f"{topic}: effort is zero in every message: the {what} is missing, so the torque channels the "
                     "model reads are empty and its labels are not to be trusted")
    elif profile["profiled"] and not profile["effort_messages"]:
        what = "measured torque" if stream == "joint_states" else "commanded torque"
        notes.append(f"{topic} has no effort ({what}) in any message")
    return notes
