"""Scenario files of generate_bags (bags/scenarios/*.yaml), validated into a Scenario.

The format is described in fault_monitor/generate_bags.py (`generate_bags --help`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from fault_monitor.resources import share_path
from sim_joint.schedule import ScheduleError, parse_schedule, read_yaml
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig
from sim_joint.trajectory import SineTrajectory

SCENARIO_DIR = "bags/scenarios"
MAX_DURATION_S = 3600.0
_SCENARIO_KEYS = {"description", "duration", "seed", "payload_kg", "noise_scale", "trajectory", "faults"}
_TRAJECTORY_KEYS = ("amplitude", "frequency", "phase", "offset")


class ScenarioError(ValueError):
    pass


@dataclass(frozen=True)
class Scenario:
    """A validated scenario file."""

    name: str
    source: str
    description: str
    duration_s: float
    seed: int
    payload_kg: float
    noise_scale: float
    trajectory: SineTrajectory
    schedule: tuple[ScheduledFault, ...]

    @property
    def num_samples(self) -> int:
        return int(round(self.duration_s * 1000))

    def sim_config(self) -> SimConfig:
        return SimConfig(trajectory=self.trajectory, payload_kg=self.payload_kg,
                         noise=NoiseConfig(scale=self.noise_scale), seed=self.seed)


def _number(data: dict, key: str, where: str, default: float | None = None) -> float:
    value = data.get(key, default)
    if value is None:
        raise ScenarioError(f"{where}: missing '{key}'")
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ScenarioError(f"{where}: '{key}' must be a finite number, got {value!r}")
    return float(value)


def parse_scenario(data: object, name: str, source: str) -> Scenario:
    """Validate a loaded scenario document; every error names the file and the key."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping with duration, seed and faults")
    unknown = set(data) - _SCENARIO_KEYS
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_SCENARIO_KEYS)}")
    duration = _number(data, "duration", source)
    if not 0 < duration <= MAX_DURATION_S:
        raise ScenarioError(f"{source}: duration must lie in (0, {MAX_DURATION_S:g}] s, got {duration:g}")
    seed = data.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ScenarioError(f"{source}: 'seed' must be an integer >= 0, got {seed!r}")
    payload = _number(data, "payload_kg", source, 0.0)
    noise_scale = _number(data, "noise_scale", source, 1.0)
    if noise_scale < 0:
        raise ScenarioError(f"{source}: noise_scale must be >= 0, got {noise_scale:g}")
    overrides = data.get("trajectory") or {}
    if not isinstance(overrides, dict) or set(overrides) - set(_TRAJECTORY_KEYS):
        raise ScenarioError(f"{source}: 'trajectory' must be a mapping of {', '.join(_TRAJECTORY_KEYS)} "
                            f"(6 values each), got {overrides!r}")
    try:
        trajectory = SineTrajectory(**{k: tuple(float(x) for x in v) for k, v in overrides.items()})
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: trajectory: {exc}") from None
    faults = data.get("faults") or []
    try:
        schedule = parse_schedule({"faults": faults}, source)
    except ScheduleError as exc:
        raise ScenarioError(str(exc)) from None
    late = [e for e in schedule if e.time_s >= duration]
    if late:
        raise ScenarioError(f"{source}: fault at {late[0].time_s:g} s is not before the end ({duration:g} s)")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{source}: 'description' must be text")
    scenario = Scenario(name, source, " ".join(description.split()), duration, seed, payload, noise_scale, trajectory,
                        tuple(schedule))
    try:  # the payload and trajectory limits, checked where the simulator checks them
        ArmSimulator(scenario.sim_config())
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    return parse_scenario(read_yaml(path, "scenario", ScenarioError), path.stem, str(path))


def scenario_files(directory: str | Path | None = None) -> list[Path]:
    root = Path(directory) if directory is not None else share_path(SCENARIO_DIR)
    files = sorted(root.glob("*.yaml"))
    if not files:
        raise ScenarioError(f"{root}: no scenario files (*.yaml)")
    return files
