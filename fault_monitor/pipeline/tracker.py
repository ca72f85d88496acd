"""Per-joint label tracking: debounce, state, what the label cannot be told from, the offset latch.

A joint's label changes after `debounce` consecutive confident windows agree on a new one;
a window below the confidence threshold, or an incomplete one, breaks the run.

The offset latch. Where a sensor offset leaves no trace once its onset has passed
(observability.py: shoulder_joint always, wrist3_joint, wrist2_joint and wrist1_joint with
little payload), the classifier sees it only while the onset (a position jump no velocity
explains) is inside its window, and says its invisible twin afterwards (F10 for F2, F6 for
F8). When the label becomes F2 or F8 on a joint whose offset is hidden, and that joint's
reading stepped (a jump up to JUMP_MEMORY_NS before the label's first window: the onset), the
tracker latches it: while the windows say the twin, the label stays. Without the step the
label is the windows' word alone and follows them back. The latch clears
  - when a position jump of the opposite sign and similar size (0.5x..2x) arrives: the
    offset went away (a recalibration, a reconnect);
  - when the windows confidently agree on a label that is neither the latched one nor its
    twin (another fault) for `debounce` hops;
  - on a restart of the data source, or on request (`clear_latches`, the monitor's
    ~/clear_latched service).
It never latches an offset within RECOVERY_NS (3 s) of a sensor-malfunction label: a frozen
encoder that recovers jumps to the joint's true position, which looks like an offset's onset
and is not one. Nor within RECOVERY_NS of a sensor-gain label on the same joint: a gain that
ends steps the reading by (1 - lambda) q, the same look (faults_b's wrist3 F1 clearing, read as
F2 by a candidate model and latched for the rest of the bag).

A window that says a sensor offset (F2, F8) where even the fault model's largest offset would
stay hidden and no onset is in it (`sensor_offset_largest`) counts as its healthy twin (F10,
F6): no offset could have shown there (bench_mismatch: a candidate's healthy wrist3 joints
called F2 under model error). Its own word stays in `raw`. So does a window whose own offset
estimate excludes every offset of the fault model (`sensor_offset_ruled_out`, models whose
estimator restarts at an onset): bench_mismatch, a healthy upperArm under 5 % model error
whose estimate swung to 0.13 deg, the smallest fault offset 1 deg, called F2 for 5 hops.

Holds: evidence another joint's fault explains. A joint's label does not change to a new
fault while
  - any other joint is labelled with a sensor malfunction (a frozen or wild encoder: the
    controller acts on a wrong reading and disturbs the whole arm), or one was within
    RECOVERY_NS ago on any joint (the reading jumps back and the controller's correction
    disturbs the arm again);
  - the new fault is a sensor gain or offset alone (F1, F2), its windows have not yet agreed
    for NEIGHBOUR_HOLD_NS, another joint's windows began to say a sensor gain or offset
    fault before them, and that joint has been labelled with it at some hop since they
    began: the sensor estimator fits every joint's sensor at once, and where the joints'
    regressors overlap (the inertia and gravity coupling of neighbours) it shares a sensor
    error between them for a few hundred milliseconds, on the neighbour before the faulty
    joint is labelled too. A label that lapses and comes back within NEIGHBOUR_HOLD_NS is
    the same fault: its windows began when the first label's did; so is a held claim whose run
    broke and resumed within NEIGHBOUR_HOLD_NS, if its own reading stepped (`_claim_since`).
    A neighbour's label that
    lapsed before the claim began holds nothing (bench_monitor: holding claims for 1.5 s
    after a lapse held back the faulty joint itself, after a healthy neighbour's claim).
    Faults whose windows begin to agree at the same hop are not held;
  - the new fault is a sensor gain or offset alone, its windows have not yet agreed for
    NEIGHBOUR_HOLD_NS, another joint's reading jumped (a position step no velocity explains:
    any, a frozen encoder's recovery included) less than JUMP_MEMORY_NS before they began,
    and this joint's has not jumped since: a sensor gain or offset begins with a step in its
    own joint's reading (bench_monitor: on the faulty joint in 29 of 30 such onsets, the 30th a
    gain at an angle near 0; never on another joint), while the coupling moves the neighbours
    smoothly. This one tells apart what timing cannot: a neighbour whose windows begin at the
    same hop as the faulty joint's, or whose claim comes after its label lapsed. Every joint's
    jumps of a hop are noted (`note_jumps`) before any joint's label is decided, so the
    joints' order does not matter.
  - the new fault is a sensor gain or offset alone, another joint is labelled with an actuator
    malfunction (F7: a limp joint sags, the controllers of the others fight it, and the model
    error of that motion enters every joint's sensor fit), and this joint's reading has not
    jumped since JUMP_MEMORY_NS before its windows began to agree: a sensor fault of its own
    would have begun with a step (bench_monitor: a shoulder F1 claimed 1.3 s into a foreArm F7).
A sensor-only claim that outlasts NEIGHBOUR_HOLD_NS stays held, by either of the neighbour and
jump holds, while the explaining joint is still labelled with its sensor gain or offset and this
joint's reading has not jumped since JUMP_MEMORY_NS before the claim began: the coupling can
share a fault with a neighbour for as long as the fault lasts (bench_monitor at alpha 0.25:
neighbours' F2 claims that outlasted NEIGHBOUR_HOLD_NS, each beside that fault's label).
A claim whose own reading stepped is labelled after NEIGHBOUR_HOLD_NS as before, and any
claim is labelled once the explaining label has ended. A sensor malfunction whose windows
agree at this hop holds the other joints' new faults of the same hop: every joint's windows
are counted before any label is decided (`classify_hop`), so the joints' order does not
decide it either. A change to healthy is never held. The windows' agreement still counts, so a fault that
persists is labelled at the first hop the hold allows; a transient has broken its run by
then. A held joint's verdict names the joint and the reason (`held_by`, `held_because`).
The cost: a real second fault is reported up to RECOVERY_NS late when it starts during or
just after a sensor malfunction; a later sensor-only fault beside a labelled sensor fault is
reported NEIGHBOUR_HOLD_NS late, and not at all if its evidence is shorter (an offset seen
only at its onset); a sensor fault whose onset step is below the jump threshold (a gain at a
joint angle near 0) beside a labelled sensor fault is not reported until that label ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fault_monitor.labels import HEALTHY, LABELS, FaultKind, FaultLabel
from fault_monitor.observability import MODE, ambiguity_set, canonical, window_label
from fault_monitor.verdict import State


# After a sensor-malfunction label, a jump is the encoder recovering and the arm settles from the
# controller's correction (the demo's frozen wrist2 encoder: bystander claims up to 2.7 s after).
RECOVERY_NS = 3_000_000_000
# A sensor-only claim beside a labelled sensor fault must hold this long (bench_monitor: the shared
# estimates on neighbours lasted 300-950 ms after debounce, 1.1 s counted from their first window).
NEIGHBOUR_HOLD_NS = 1_500_000_000
# A neighbour's claim came up to 2.9 s after the faulty joint's onset step (bench_monitor: a foreArm F2
# whose label lapsed, upperArm claiming it after the lapse).
JUMP_MEMORY_NS = 5_000_000_000
OFFSET_AFTER_ONSET = MODE["sensor_offset_after_onset"]
MALFUNCTION_HOLD = "had a sensor malfunction"
NEIGHBOUR_HOLD = "has a sensor fault that can explain it"
JUMP_HOLD = "had a sensor onset (a position jump) that can explain it"
LIMP_HOLD = "has an actuator malfunction that can explain it"


@dataclass
class JointTrack:
    current: FaultLabel | None = None
    since_ns: int = 0
    candidate: FaultLabel | None = None
    run: int = 0
    run_since_ns: int = 0                  # stamp of the first window of the current run
    hidden: np.ndarray | None = None       # hidden modes of the latest classified window
    latched: FaultLabel | None = None
    latched_jump: float = 0.0              # the onset jump that the latch belongs to (rad)
    last_jump: float = 0.0                 # the latest significant jump (rad)
    jumps_ns: tuple[int, ...] = ()         # hops with a significant jump, the last JUMP_MEMORY_NS
    malfunction_ns: int | None = None      # the latest hop whose label was a sensor malfunction
    sensor_gain_ns: int | None = None      # the latest hop whose label was a sensor gain (F1, F5, F9)
    evidence_since_ns: int = 0             # first window of the run that made the current label
    sensor_fault: tuple[int, int] | None = None   # (evidence since, latest hop) of a sensor gain or offset label
    held_claim: tuple[FaultLabel, int, int] | None = None   # (label, evidence since, latest hop) of a held claim
    raw: FaultLabel | None = None          # the latest window's own prediction ...
    confidence: float = 0.0                # ... its probability ...
    confident: bool = False                # ... at or above the threshold ...
    probabilities: tuple[float, ...] = ()  # ... and all ten


@dataclass(frozen=True)
class Decision:
    state: State
    label: FaultLabel | None
    raw: FaultLabel | None
    confidence: float
    ambiguous_with: tuple[FaultLabel, ...]
    latched: bool
    since_ns: int
    probabilities: tuple[float, ...] = ()
    held_by: int | None = None     # the joint whose fault holds this joint's new fault back
    held_because: str = ""         # MALFUNCTION_HOLD, NEIGHBOUR_HOLD or JUMP_HOLD


class Tracker:
    def __init__(self, joints: int, debounce: int, confidence_threshold: float) -> None:
        self.debounce = debounce
        self.confidence_threshold = confidence_threshold
        self.tracks = [JointTrack() for _ in range(joints)]

    def reset(self) -> None:
        self.tracks = [JointTrack() for _ in self.tracks]

    def clear_latches(self) -> int:
        cleared = sum(t.latched is not None for t in self.tracks)
        for t in self.tracks:
            t.latched = None
        return cleared

    def note_jumps(self, jumps, stamp_ns: int) -> None:
        """Note every joint's position jump of this hop (rad, 0: none), before any joint's `classified`."""
        for track, jump in zip(self.tracks, jumps):
            self._watch_jump(track, float(jump), stamp_ns)

    def classify_hop(self, windows: list[tuple[int, np.ndarray, np.ndarray]], commands: bool,
                     stamp_ns: int) -> dict[int, Decision]:
        """Decide a hop's classified joints, (joint, probabilities, hidden modes) each, at once.

        Every joint's windows are counted before any joint's label is decided, so a sensor
        malfunction whose windows agree for `debounce` hops at this hop holds the neighbours'
        new faults of the same hop, whatever the joints' order (bench_monitor: a shoulder F1
        labelled at the hop upperArm's frozen encoder was, 206 ms after its onset).
        """
        for j, probabilities, hidden in windows:
            self._count_window(j, probabilities, hidden, stamp_ns)
        return {j: self._decide(j, commands, stamp_ns) for j, _, _ in windows}

    def _count_window(self, j: int, probabilities: np.ndarray, hidden: np.ndarray, stamp_ns: int) -> None:
        track = self.tracks[j]
        k = int(np.argmax(probabilities))
        raw, confidence = LABELS[k], float(probabilities[k])
        track.hidden, track.raw, track.confidence = hidden, raw, confidence
        track.probabilities = tuple(float(x) for x in probabilities)
        track.confident = confident = confidence >= self.confidence_threshold
        said = raw
        if track.latched is not None and confident:
            if raw is canonical(track.latched, hidden) or raw is track.latched:
                said = track.latched   # the window agrees with the latch (it cannot see the offset)
        else:
            said = window_label(raw, hidden)   # an offset claim where no such offset can show or its estimate rules out
        if confident and said is track.candidate and track.run > 0:
            track.run += 1
        elif confident:
            track.candidate, track.run, track.run_since_ns = said, 1, stamp_ns
        else:
            track.run = 0

    def _decide(self, j: int, commands: bool, stamp_ns: int) -> Decision:
        track = self.tracks[j]
        said = track.candidate
        self._record_sensor_labels(track, stamp_ns)
        held_by, because = None, ""
        if track.run >= self.debounce and said is not track.current:
            since = self._claim_since(track, said)
            held_by, because = self._holder(j, said, stamp_ns, since) if said.is_fault else (None, "")
            track.held_claim = (said, since, stamp_ns) if held_by is not None else None
            if held_by is None:
                track.current, track.since_ns, track.evidence_since_ns = said, stamp_ns, track.run_since_ns
                self._maybe_latch(track, track.hidden, stamp_ns)
        if track.latched is not None and track.current is not track.latched:
            track.latched = None   # another fault, agreed on for `debounce` windows
        state = (State.SENSOR_ONLY if not commands else State.CLASSIFIED) if track.confident \
            else State.LOW_CONFIDENCE
        return Decision(state, track.current, track.raw, track.confidence, self._ambiguous(track),
                        track.latched is not None, track.since_ns, track.probabilities, held_by, because)

    @staticmethod
    def _claim_since(track: JointTrack, said: FaultLabel) -> int:
        """Return when the evidence for `said` began: a held claim that broke and resumed is the same claim.

        A run of windows broken by one unsure window begins again; held, it would be young again and
        held again (faults_b: a wrist1 F2 beside upperArm's F8, its runs of 0.4-1.4 s each held for
        3.5 s). A run that resumes within NEIGHBOUR_HOLD_NS of the same label's held claim keeps its
        first window, as a sensor label that lapses and comes back does, if the joint's own reading
        stepped (JUMP_MEMORY_NS before that window): its own onset. Claims without one stay young
        at every run (bench_mismatch, the URDF alone: merged, the flickering claims of a healthy
        arm under model error were labelled, 161 -> 191 false alarms per joint-hour at 10 %).
        """
        claim = track.held_claim
        if claim is not None and claim[0] is said and track.run_since_ns - claim[2] < NEIGHBOUR_HOLD_NS \
                and any(at >= claim[1] - JUMP_MEMORY_NS for at in track.jumps_ns):
            return claim[1]
        return track.run_since_ns

    def _pending_malfunction(self, k: int) -> bool:
        """Joint k's windows agree on a sensor malfunction for `debounce` hops: its label at this hop."""
        t = self.tracks[k]
        return t.candidate is not None and t.candidate.sensor is FaultKind.MALFUNCTION and t.run >= self.debounce

    def _holder(self, j: int, said: FaultLabel, stamp_ns: int, run_since_ns: int) -> tuple[int | None, str]:
        """Return the joint whose fault holds j's new fault `said` back, and why; (None, "") when none does."""
        for k, t in enumerate(self.tracks):
            if k == j:
                continue
            if (t.current is not None and t.current.sensor is FaultKind.MALFUNCTION) \
                    or (said.sensor is not FaultKind.MALFUNCTION and self._pending_malfunction(k)):
                return k, MALFUNCTION_HOLD
        # a malfunction label that ended less than RECOVERY_NS ago (malfunction_ns: its last hop), on any joint
        for k, t in enumerate(self.tracks):
            ended = t.current is None or t.current.sensor is not FaultKind.MALFUNCTION
            if ended and t.malfunction_ns is not None and stamp_ns - t.malfunction_ns < RECOVERY_NS:
                return k, MALFUNCTION_HOLD
        if said.actuator is not FaultKind.HEALTHY or said.sensor not in (FaultKind.GAIN, FaultKind.OFFSET):
            return None, ""
        young = stamp_ns - run_since_ns < NEIGHBOUR_HOLD_NS
        own_jumps = self.tracks[j].jumps_ns
        own_onset = any(at >= run_since_ns - JUMP_MEMORY_NS for at in own_jumps)

        def holds(t: JointTrack) -> bool:   # within NEIGHBOUR_HOLD_NS, or while t's sensor label explains it
            labelled = t.current is not None and t.current.sensor in (FaultKind.GAIN, FaultKind.OFFSET)
            return young or (labelled and not own_onset)

        for k, t in enumerate(self.tracks):   # the first joint to show a sensor fault explains later claims
            if k != j and t.sensor_fault is not None and t.sensor_fault[0] < run_since_ns <= t.sensor_fault[1] \
                    and holds(t):
                return k, NEIGHBOUR_HOLD
        for k, t in enumerate(self.tracks):   # a limp actuator: the arm sags and every joint's fit is disturbed
            if k != j and t.current is not None and t.current.actuator is FaultKind.MALFUNCTION and not own_onset:
                return k, LIMP_HOLD
        own_latest = own_jumps[-1] if own_jumps else None
        for k, t in enumerate(self.tracks):   # another joint's reading stepped, this one's did not since
            if k != j and any(0 <= run_since_ns - at < JUMP_MEMORY_NS and (own_latest is None or own_latest < at)
                              for at in t.jumps_ns) and holds(t):
                return k, JUMP_HOLD
        return None, ""

    @staticmethod
    def _record_sensor_labels(track: JointTrack, stamp_ns: int) -> None:
        """Note the label this hop began with: the holds read when a malfunction, a sensor gain or offset was."""
        label = track.current
        if label is None:
            return
        if label.sensor is FaultKind.MALFUNCTION:
            track.malfunction_ns = stamp_ns
        elif label.sensor in (FaultKind.GAIN, FaultKind.OFFSET):
            if label.sensor is FaultKind.GAIN:
                track.sensor_gain_ns = stamp_ns
            # a label that lapsed less than NEIGHBOUR_HOLD_NS ago and came back is the same fault
            lapsed = track.sensor_fault is None or stamp_ns - track.sensor_fault[1] >= NEIGHBOUR_HOLD_NS
            track.sensor_fault = (track.evidence_since_ns if lapsed else track.sensor_fault[0], stamp_ns)

    def not_classified(self, j: int, state: State) -> Decision:
        track = self.tracks[j]
        track.run = 0
        return Decision(state, track.current, None, 0.0, (), track.latched is not None, track.since_ns)

    @staticmethod
    def _watch_jump(track: JointTrack, jump: float, stamp_ns: int) -> None:
        if not jump:
            return
        track.jumps_ns = tuple(at for at in track.jumps_ns if stamp_ns - at < JUMP_MEMORY_NS) + (stamp_ns,)
        if track.latched is not None and track.latched_jump and np.sign(jump) == -np.sign(track.latched_jump) \
                and 0.5 <= abs(jump) / abs(track.latched_jump) <= 2.0:
            track.latched = None   # the offset went away
            if track.current is not None and track.current.sensor is FaultKind.OFFSET:
                track.candidate, track.run = None, 0
        track.last_jump = jump

    def _maybe_latch(self, track: JointTrack, hidden: np.ndarray, stamp_ns: int) -> None:
        label = track.current
        if label is None or label.sensor is not FaultKind.OFFSET:
            return
        if track.malfunction_ns is not None and stamp_ns - track.malfunction_ns <= RECOVERY_NS:
            return   # the jump is a frozen encoder catching up with the joint (it recovered), not an onset
        if track.sensor_gain_ns is not None and stamp_ns - track.sensor_gain_ns <= RECOVERY_NS:
            return   # the jump is a sensor gain ending (the reading steps by (1 - lambda) q), not an onset
        if not any(at >= track.evidence_since_ns - JUMP_MEMORY_NS for at in track.jumps_ns):
            return   # no onset step: the windows' word alone, which they may take back (bench_mismatch: a
            #          healthy wrist3 read as F2 for 10 hops, then latched for good)
        if hidden[OFFSET_AFTER_ONSET]:   # the offset will be invisible once its onset leaves the window
            track.latched, track.latched_jump = label, track.last_jump

    @staticmethod
    def _ambiguous(track: JointTrack) -> tuple[FaultLabel, ...]:
        label = track.current
        if label is None or label is HEALTHY or track.latched is not None or track.hidden is None:
            return ()
        return tuple(other for other in ambiguity_set(label, track.hidden) if other is not label)
