"""Fault schedules: YAML files and the `fault.<joint>` parameter strings, validated.

YAML:
    faults:
      - {at: 5.0, joint: wrist1_joint, label: F6}                 # nominal severity
      - {at: 8.0, joint: upperArm_joint, label: F1, sensor_gain: 0.85}
      - {at: 12.0, joint: wrist1_joint, label: F10}               # clear (also: clear)
Parameter string (sim_joint's `fault.<joint>` parameters):  "F6", "F6 actuator_offset=1.2",
"clear". Every error names the offending entry and says what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from fault_monitor.labels import HEALTHY, UnknownLabelError, get_label
from sim_joint.faults import HEALTHY_JOINT, JointFault, fault_for
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ScheduledFault

OVERRIDES = ("sensor_gain", "sensor_offset", "actuator_gain", "actuator_offset")
CLEAR_WORDS = ("clear", "healthy", "none", "F10")
_ENTRY_KEYS = {"at", "joint", "label", *OVERRIDES}


class ScheduleError(ValueError):
    pass


def torque_limit_of(joint: int) -> float:
    from sim_joint.robot import load_robot

    return float(load_robot().torque_limit[joint])


def make_fault(label_text: str, joint: int, overrides: dict[str, float], where: str) -> JointFault:
    """Return the JointFault for a label with optional parameter overrides; ScheduleError names `where`."""
    if label_text.strip().lower() in {w.lower() for w in CLEAR_WORDS}:
        if overrides:
            raise ScheduleError(f"{where}: a clear/F10 entry takes no fault parameters, got {sorted(overrides)}")
        return HEALTHY_JOINT
    try:
        label = get_label(label_text)
    except UnknownLabelError as exc:
        raise ScheduleError(f"{where}: {exc}") from None
    if label is HEALTHY:
        return HEALTHY_JOINT
    for key, value in overrides.items():
        if key not in OVERRIDES:
            raise ScheduleError(f"{where}: unknown fault parameter {key!r}; allowed: {', '.join(OVERRIDES)}")
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise ScheduleError(f"{where}: {key} must be a finite number, got {value!r}")
    try:
        return fault_for(label, torque_limit_of(joint), **{k: float(v) for k, v in overrides.items()})
    except ValueError as exc:
        raise ScheduleError(f"{where}: {exc}") from None


def joint_index(name: object, where: str) -> int:
    if isinstance(name, str) and name in JOINT_NAMES:
        return JOINT_NAMES.index(name)
    raise ScheduleError(f"{where}: unknown joint {name!r}; expected one of {', '.join(JOINT_NAMES)}")


def parse_schedule(data: object, source: str = "schedule") -> list[ScheduledFault]:
    """Validate a loaded YAML document ({faults: [...]}) into ScheduledFaults sorted by time."""
    if data is None:
        return []
    if not isinstance(data, dict) or set(data) - {"faults"}:
        raise ScheduleError(f"{source}: expected a mapping with one key 'faults' (a list of entries)")
    entries = data.get("faults") or []
    if not isinstance(entries, list):
        raise ScheduleError(f"{source}: 'faults' must be a list of entries")
    out = []
    for n, entry in enumerate(entries):
        where = f"{source}: faults[{n}]"
        if not isinstance(entry, dict):
            raise ScheduleError(f"{where}: expected a mapping like {{at: 5.0, joint: wrist1_joint, label: F6}}")
        unknown = set(entry) - _ENTRY_KEYS
        if unknown:
            raise ScheduleError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_ENTRY_KEYS)}")
        for key in ("at", "joint", "label"):
            if key not in entry:
                raise ScheduleError(f"{where}: missing '{key}'")
        at = entry["at"]
        if not isinstance(at, (int, float)) or isinstance(at, bool) or not math.isfinite(at) or at < 0:
            raise ScheduleError(f"{where}: 'at' must be a time in seconds >= 0, got {at!r}")
        joint = joint_index(entry["joint"], where)
        overrides = {k: entry[k] for k in OVERRIDES if k in entry}
        out.append(ScheduledFault(float(at), joint, make_fault(str(entry["label"]), joint, overrides, where)))
    return sorted(out, key=lambda e: e.time_s)


def read_yaml(path: str | Path, what: str, error: type[ValueError]) -> object:
    """Load a YAML file's document; raise `error` with a one-line message naming the file otherwise."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}); YAML files are UTF-8") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
        raise error(f"{path}: not valid YAML ({where}{problem})") from None


def load_schedule(path: str | Path) -> list[ScheduledFault]:
    return parse_schedule(read_yaml(path, "fault schedule", ScheduleError), str(path))


def parse_fault_parameter(text: str, joint: int) -> JointFault:
    """'F6', 'F6 actuator_offset=1.2', 'clear' -> JointFault; ScheduleError on anything else."""
    where = f"fault.{JOINT_NAMES[joint]}={text!r}"
    words = text.split()
    if not words:
        raise ScheduleError(f"{where}: empty; use a label F1..F10, a name, or 'clear'")
    overrides: dict[str, float] = {}
    for word in words[1:]:
        key, sep, value = word.partition("=")
        if not sep:
            raise ScheduleError(f"{where}: expected key=value after the label, got {word!r}")
        try:
            overrides[key] = float(value)
        except ValueError:
            raise ScheduleError(f"{where}: {key} must be a number, got {value!r}") from None
    return make_fault(words[0], joint, overrides, where)
