"""One input stream's ring buffers, indexed by header stamp, with every problem counted.

Samples are indexed by stamp (index = round(stamp / 1 ms)), never by arrival time, so
/joint_states and /joint_commands align exactly. Per monitored joint the ring holds each
field and, per slot, the sample index written there: a window is complete for a joint only
if all its samples are present. A message may carry a subset of the joints (another message
the rest); names the monitor does not watch are counted, not used.

Time bases. A stamp further than `tolerance` samples from the newest one (either way) is
HELD: if the next message continues from it, the source started a new time base (a restart
when it went back, a jump when it went forward): the buffer resets and a StreamEvent says
so; if not, the held message was an outlier (a garbage or hostile stamp) and is dropped and
counted. So one bad stamp costs one message, a real restart one message of delay, and no
stamp can make the pipeline walk an hour of hops. Each stream keeps its own time base: a
restart of one stream never drops the other's queued samples.
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass, field

import numpy as np

from fault_monitor.pipeline.config import SAMPLE_PERIOD_NS
from fault_monitor.pipeline.decode import Rows

REJECT_REASONS = ("undecodable", "zero_stamp", "length_mismatch", "non_finite", "missing_effort", "missing_position",
                  "duplicate_stamp", "too_old", "future_stamp", "past_stamp")
FIELDS = {"joint_states": ("position", "velocity", "effort"), "joint_commands": ("position", "effort")}
VALUE_FIELDS = {"joint_states": ("position", "effort"), "joint_commands": ("position",)}  # must be finite
NAME_CACHE = 64


@dataclass
class StreamCounters:
    messages: int = 0
    samples: int = 0                     # (message, joint) samples written
    out_of_order: int = 0
    gaps: int = 0
    dropped_samples: int = 0             # samples skipped over by gaps
    unknown_joint_messages: int = 0      # messages naming joints the monitor does not watch
    missing_joint_messages: int = 0      # messages lacking a monitored joint
    without_velocity: int = 0            # messages whose velocity is absent (derived from position)
    without_effort: int = 0              # /joint_commands without commanded torque
    restarts: int = 0                    # new time base, backwards
    jumps_forward: int = 0               # new time base, forwards
    stalls: int = 0                      # silences of stale_timeout or longer (wall clock), the stream resumed
    longest_stall_s: float = 0.0
    rejected: Counter = field(default_factory=lambda: Counter(dict.fromkeys(REJECT_REASONS, 0)))
    first_arrival_ns: int = 0
    last_arrival_ns: int = 0

    def as_dict(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k != "rejected"}
        return out | {"rejected": {k: int(v) for k, v in self.rejected.items()}}


@dataclass(frozen=True)
class StreamEvent:
    stream: str
    kind: str                            # "restart" | "jump_forward"
    from_index: int
    to_index: int


class StreamBuffer:
    def __init__(self, name: str, joints: tuple[str, ...], capacity: int, tolerance: int) -> None:
        self.name = name
        self.joints = joints
        self.capacity = capacity
        self.tolerance = tolerance
        self.fields = FIELDS[name]
        self.counters = StreamCounters()
        self._columns: OrderedDict[tuple[str, ...], np.ndarray] = OrderedDict()
        self._held: tuple | None = None
        self.reset()

    def reset(self) -> None:
        c, j = self.capacity, len(self.joints)
        self.values = {f: np.full((c, j), np.nan) for f in self.fields}
        self.index = np.full((c, j), -1, dtype=np.int64)
        self.arrival = np.zeros(c, dtype=np.int64)
        self.newest = -1

    # -- writing ----------------------------------------------------------------------
    def write(self, rows: Rows, arrival_ns: np.ndarray) -> list[StreamEvent]:
        """Accept decoded messages (one name list) with their arrival times; return the stream events."""
        c = self.counters
        n = rows.stamps_ns.shape[0]
        c.messages += n
        if not n:
            return []
        cols = self._columns_of(rows.names)
        if not (cols >= 0).any():  # nothing monitored (a gripper on the same topic): neither data nor a sign of life
            return []
        arrival = np.asarray(arrival_ns, dtype=np.int64)
        c.first_arrival_ns = c.first_arrival_ns or int(arrival[0])
        c.last_arrival_ns = max(c.last_arrival_ns, int(arrival[-1]))
        if rows.columns.get("velocity") is None and "velocity" in self.fields:
            c.without_velocity += n
        if self.name == "joint_commands" and rows.columns.get("effort") is None:
            c.without_effort += n
        values = {f: (rows.columns[f][:, cols] if rows.columns.get(f) is not None else np.full((n, len(cols)), np.nan))
                  for f in self.fields}
        stamps = rows.stamps_ns
        valid = stamps > 0
        c.rejected["zero_stamp"] += int((~valid).sum())
        # A message with a non-finite monitored value is rejected whole, before its stamp is trusted: it
        # neither moves the time base nor passes for a duplicate (a window needs every joint anyway).
        finite = np.logical_and.reduce([np.isfinite(values[f][:, cols >= 0]).all(axis=1)
                                        for f in VALUE_FIELDS[self.name]])
        c.rejected["non_finite"] += int((valid & ~finite).sum())
        valid &= finite
        index = (stamps + SAMPLE_PERIOD_NS // 2) // SAMPLE_PERIOD_NS
        return self._admit(index[valid], {f: v[valid] for f, v in values.items()}, arrival[valid], cols)

    def _columns_of(self, names: tuple[str, ...]) -> np.ndarray:
        """Message column of each monitored joint (-1: absent); counts unknown/missing names."""
        cols = self._columns.get(names)
        if cols is None:
            cols = np.array([names.index(n) if n in names else -1 for n in self.joints], dtype=np.int64)
            self._columns[names] = cols
            if len(self._columns) > NAME_CACHE:  # a publisher cycling through name orders
                self._columns.popitem(last=False)
        else:
            self._columns.move_to_end(names)
        if (cols < 0).any():
            self.counters.missing_joint_messages += 1
        if len(names) > int((cols >= 0).sum()):
            self.counters.unknown_joint_messages += 1
        return cols

    def _admit(self, index: np.ndarray, values: dict, arrival: np.ndarray, cols: np.ndarray) -> list[StreamEvent]:
        """Write rows, resolving stamps that leave the time base (see module doc)."""
        events: list[StreamEvent] = []
        pos, n = 0, index.shape[0]
        while pos < n:
            if self._held is not None:
                events += self._resolve_held(int(index[pos]))
                continue
            newest = self.newest
            running = np.maximum.accumulate(np.concatenate(([newest], index[pos:])))[:-1]
            away = (running >= 0) & (np.abs(index[pos:] - running) > self.tolerance)
            stop = pos + int(np.argmax(away)) if away.any() else n
            if stop > pos:
                self._store(index[pos:stop], {f: v[pos:stop] for f, v in values.items()}, arrival[pos:stop], cols)
            if stop < n:  # hold the row that left the time base until the next one says what it was
                self._held = (int(index[stop]), {f: v[stop:stop + 1] for f, v in values.items()},
                              arrival[stop:stop + 1], cols)
                stop += 1
            pos = stop
        return events

    def _resolve_held(self, next_index: int) -> list[StreamEvent]:
        held_index, held_values, held_arrival, held_cols = self._held
        self._held = None
        if abs(next_index - held_index) > self.tolerance:  # the held stamp was an outlier
            self.counters.rejected["future_stamp" if held_index > self.newest else "past_stamp"] += 1
            return []
        kind = "restart" if held_index < self.newest else "jump_forward"
        event = StreamEvent(self.name, kind, self.newest, held_index)
        if kind == "restart":
            self.counters.restarts += 1
        else:
            self.counters.jumps_forward += 1
        self.reset()
        self._store(np.array([held_index]), held_values, held_arrival, held_cols)
        return [event]

    def _store(self, index: np.ndarray, values: dict, arrival: np.ndarray, cols: np.ndarray) -> None:
        c = self.counters
        previous = np.maximum.accumulate(np.concatenate(([self.newest], index)))[:-1]
        seen = previous >= 0
        too_old = seen & (index <= previous - (self.capacity - self.tolerance))
        present = np.flatnonzero(cols >= 0)
        slots = index % self.capacity
        _, first = np.unique(index, return_index=True)
        repeated = np.ones(index.size, dtype=bool)
        repeated[first] = False
        already = (self.index[slots][:, present] == index[:, None]).all(axis=1) if present.size else repeated
        duplicate = (repeated | already) & ~too_old
        keep = ~too_old & ~duplicate
        c.rejected["too_old"] += int(too_old.sum())
        c.rejected["duplicate_stamp"] += int(duplicate.sum())
        if not keep.any():
            return
        index, slots, arrival, previous, seen = index[keep], slots[keep], arrival[keep], previous[keep], seen[keep]
        kept = {f: v[keep][:, present] for f, v in values.items()}   # finite: write() rejected the rest
        c.out_of_order += int((seen & (index < previous)).sum())
        jump = seen & (index > previous + 1)
        c.gaps += int(jump.sum())
        c.dropped_samples += int((index - previous - 1)[jump].sum())
        # Only this message's joints are touched: another message may carry the others.
        rows, columns = slots[:, None], present[None, :]
        self.index[rows, columns] = index[:, None]
        for f in self.fields:
            self.values[f][rows, columns] = kept[f]
        self.arrival[slots] = np.maximum(self.arrival[slots], arrival)
        self.newest = max(self.newest, int(index.max()))
        c.samples += index.size * present.size

    # -- reading ----------------------------------------------------------------------
    def present(self, index: np.ndarray) -> np.ndarray:
        """(..., J) bool: sample `index` of each joint is stored (index any shape)."""
        return self.index[index % self.capacity] == np.asarray(index)[..., None]

    def gather(self, field_name: str, index: np.ndarray) -> np.ndarray:
        """(..., J) values of `field_name` at sample indices (any shape); NaN where absent."""
        return self.values[field_name][index % self.capacity]

    def oldest(self) -> int:
        """Return the oldest sample index stored in the current time base (-1: none)."""
        stored = self.index.max(axis=1)
        stored = stored[(stored >= 0) & (stored > self.newest - self.capacity)]
        return int(stored.min()) if stored.size else -1

    def arrival_of(self, index: int) -> int:
        slot = index % self.capacity
        return int(self.arrival[slot]) if (self.index[slot] == index).any() else 0
