"""`replay_offline`: one bag through the monitor's pipeline, its report, output bag and timeline.

    report, score = replay_offline(Path("bags/faults_a.mcap"), load_model(), ReplayOptions(), out=Path("o.mcap"))

`out` (an .mcap path) also gets <out without .mcap>.report.json, .report.md and
.timeline.png beside it (`write_bag=False`: those only); without `out` nothing is written. `score` is None when the bag
has no /fault_truth (the labels are then reported, not scored).
"""

from __future__ import annotations

import time
from pathlib import Path

from fault_monitor.model_io import LoadedModel, describe_operating_point
from fault_monitor.pipeline import STREAMS
from fault_monitor.replay.inputs import stream_notes
from fault_monitor.replay.metadata import Payload
from fault_monitor.replay.options import COMMANDS, STATES, TRUTH, ReplayOptions, UsageError
from fault_monitor.replay.report import ReplayReport, read_dict, write_report
from fault_monitor.replay.session import OfflineSession, run_session
from fault_monitor.replay.timeline import plot_timeline
from fault_monitor.scoring import ScoreReport


def replay_offline(bag: Path, model: LoadedModel, options: ReplayOptions = ReplayOptions(),
                   out: Path | None = None, write_bag: bool = True) -> tuple[ReplayReport, ScoreReport | None]:
    start = time.perf_counter()
    if options.alpha is not None:     # this replay's labels at that point (the monitor's operating_point_alpha)
        model = model.at_alpha(options.alpha)
    session, read, payload = run_session(Path(bag), model, options, out if write_bag else None)
    present = {session.routes[t][0] for t in session.routes}
    if STATES not in present:
        listing = ", ".join(sorted(session.routes)) or "none"
        raise UsageError(f"{bag}: no sensor stream: no {STATES} was read (topics: {listing}); "
                         f"map one with --topic-map SOURCE:={STATES}")
    has_truth = TRUTH in present and bool(session.scorer.truth)
    score = session.scorer.report() if has_truth else None
    report = ReplayReport(
        bag=str(bag), model={"id": model.model_id, "input": model.spec.kind, "window": model.window,
                             "alpha": (model.meta.get("operating_point") or {}).get("alpha"),
                             "operating_point": describe_operating_point(model.meta.get("operating_point"))},
        payload={"kg": payload.kg, "source": payload.source}, read=read_dict(read),
        streams={s: session.profiles[s].to_dict() | {"counters": session.pipeline.streams[s].counters.as_dict()}
                 for s in STREAMS},
        events=session.events,
        hops={"total": session.hops, "classified": session.classified_hops, "events": session.event_count},
        windows={"classified": session.pipeline.classifier.windows_classified,
                 "incomplete": session.pipeline.classifier.windows_incomplete,
                 "sensor_only": session.pipeline.classifier.windows_sensor_only},
        truth={"present": has_truth, "messages": session.truth_messages, "undecodable": session.truth_undecodable},
        labels=session.changes.to_dict(), score=score.to_dict() if score is not None else None,
        notes=notes(session, model, present, payload),
        seconds_of_data=session.profiles["joint_states"].data_seconds, wall_s=time.perf_counter() - start)
    if out is not None:
        base = out.with_suffix("")
        write_report(report, score, base)
        if options.timeline:
            title = f"{Path(bag).name}: " + ("truth (grey) and " if has_truth else "") + \
                f"monitor label (red), {model.model_id}"
            plot_timeline(session.scorer, session.monitored, Path(f"{base}.timeline.png"), title,
                          session.changes.origin_ns)
    return report, score


def notes(session: OfflineSession, model: LoadedModel, present: set[str], payload: Payload) -> list[str]:
    """Plain sentences on what the bag lacks and what that means for the labels."""
    out: list[str] = []
    listing = ", ".join(sorted(session.routes)) or "none"
    if COMMANDS not in present:
        if model.spec.kind == "residual":
            out.append(f"no {COMMANDS}: sensor-side diagnosis only; actuator faults cannot be claimed (topics: "
                       f"{listing}). Map a reference topic with --topic-map SOURCE:={COMMANDS}.")
        else:
            out.append(f"no reference: the bag has no {COMMANDS} (topics: {listing}). This model's input (Eq. 12, "
                       f"{model.spec.kind}) needs the reference position, so it makes no fault claims: every joint "
                       "is reported WARN 'no reference'. The input streams are still checked. Map a reference topic "
                       f"with --topic-map SOURCE:={COMMANDS}.")
    if TRUTH in present and session.truth_undecodable:   # without truth, the score line says so
        out.append(f"{session.truth_undecodable} of {session.truth_messages} {TRUTH} messages could not be decoded "
                   "(not used for scoring)")
    profiles = {s: p.to_dict() for s, p in session.profiles.items()}
    joint_map = session.options.joint_map
    seen = set(profiles["joint_states"]["joints"])
    if seen and not {joint_map.get(n, n) for n in seen} & set(session.monitored):
        out.append(f"none of the monitored joints ({', '.join(session.monitored)}) appear in {STATES} (it names "
                   f"{', '.join(sorted(seen))}): map them with --joint-map BAG_NAME:=MONITORED_NAME")
    else:
        for stream in STREAMS:
            if profiles[stream]["messages"]:
                out += stream_notes(stream, profiles[stream], session.monitored, joint_map)
    out += _time_base_notes(session)
    if payload.note:
        out.append(payload.note)
    return out


def _time_base_notes(session: OfflineSession) -> list[str]:
    out = []
    for stream, buffer in session.pipeline.streams.items():
        c = buffer.counters
        if c.restarts or c.jumps_forward:
            out.append(f"{stream}: the stamps started a new time base {c.restarts + c.jumps_forward} time(s) "
                       f"({c.restarts} back, {c.jumps_forward} ahead): buffers reset, labels start over there")
        far = c.rejected.get("future_stamp", 0) + c.rejected.get("past_stamp", 0)
        if far:
            out.append(f"{stream}: {far} message(s) stamped far from their neighbours were dropped as outliers")
    return out
