"""What the physics can and cannot see, computed per window from the residual front end.

A fault class is only as visible as its smallest fault's trace in the residuals. Per
window and joint (the "residual" input, model_input.py), from the sensor estimator's
standard errors (sensor_estimator.py: marginal, every other parameter free) and the
correlation rho of the joint's own offset and gain estimates:
- sensor offset vs healthy: hidden when the offset's standard error exceeds offset_min / z
  and no position jump (the onset) lies in the window. With `gain_vs_offset` the error is
  the one with the gain held at zero, std sqrt(1 - rho^2); without it (the shipped rule) the
  marginal one. It stays at its prior where the joint's angle never enters the dynamics
  (shoulder_joint), and where gravity barely loads it (wrist3_joint, wrist2_joint without
  payload): there F2 reads as F10 and F8 as F6.
- sensor gain vs healthy: the same with the gain's standard error and kappa_min (a slow,
  small motion): F1 reads as F10, F5 as F4, F9 as F6.
- sensor gain vs offset (only with `gain_vs_offset`): a gain error (lambda - 1) q is an
  offset while q barely moves in the window. The marginal standard error separates them: a
  gain is told from every offset when kappa > z gain_std, an offset from every gain when
  |f_b| > z offset_std. Otherwise F1 reads as F2 and F9 as F8 (and back); no position jump
  helps, since both faults start with one.
- sensor offset ruled out (only with `offset_rule_out`; read by the tracker alone, not a
  twin): no onset in the window and the window's offset estimate, plus its margin, stays
  below offset_min. The data exclude every offset of the fault model, whatever the network
  says. It needs an estimate that restarts at an onset (sensor_estimator.py `restart_jump`):
  a fit through the onset keeps the healthy past and reads a real offset small for seconds.
  With `offset_rule_out_settle_s` it also waits until the fit has gathered that long since it
  last forgot its past (`fit_age` over the whole window): the settling right after the step
  biases the estimate (a 1.4 degree offset on wrist1_joint read 0.5 +- 0.06 degrees for 1 s).
- actuator gain (r_a = (rho - 1) tau_cmd): hidden when (1 - rho_max) RMS(tau_cmd) is below
  z torque-noise standard errors over the window (no torque demanded); told from an offset
  only when tau_cmd varies: (1 - rho_max) std(tau_cmd) against the same bound.
- without /joint_commands no actuator mode is visible at all.

Two labels are indistinguishable in a window when they differ only in hidden modes. The
ambiguity SET of a label is what the monitor publishes (`ambiguous_with`, the set less the
label itself); its CANONICAL member (the simplest explanation: healthy before offset before
gain before malfunction) is what the classifier is trained to say there, so the label does
not flip between twins that look the same. `table` aggregates the per-window result over
sampled windows into the per-joint table of README and /diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fault_monitor.labels import LABELS, FaultKind, FaultLabel, label_for_kinds

SIGNAL = {"r_a": 0, "tau_cmd": 1, "delta_sensor": 2, "jump": 3, "r_m": 4, "offset_std": 5, "gain_std": 6,
          "offset_z": 7, "gain_z": 8, "offset_single": 9, "gain_single": 10, "frozen": 11,
          "offset_gain_corr": 12, "fit_age": 13}   # model_input.RESIDUAL_SIGNALS
# Preference among twins: what the label says when the physics cannot decide.
_RANK = {FaultKind.HEALTHY: 0, FaultKind.OFFSET: 1, FaultKind.GAIN: 2, FaultKind.MALFUNCTION: 3}
HIDDEN_MODES = ("sensor_offset", "sensor_gain", "actuator_gain", "actuator_gain_vs_offset", "actuator",
                "sensor_offset_after_onset",   # hidden once the onset has left the window
                "sensor_gain_vs_offset",
                "sensor_offset_largest",       # even the largest offset (offset_max) is hidden, no onset
                "sensor_offset_ruled_out")     # the estimate excludes every offset of the fault model, no onset
# sensor_offset_largest and sensor_offset_ruled_out make no twins (_component_class): the tracker reads them.
MODE = {name: i for i, name in enumerate(HIDDEN_MODES)}


@dataclass(frozen=True)
class ObservabilityConfig:
    """The smallest faults the monitor is meant to see (the fault model's ranges) and the margin z."""

    z: float = 3.0
    offset_min: float = math.radians(1.0)           # rad
    offset_max: float = math.radians(3.0)           # rad: the fault model's largest offset
    kappa_min: float = 1.0 / 0.95 - 1.0             # sensor gain 0.95
    actuator_gain_min: float = 0.10                 # rho 0.90
    torque_noise: tuple[float, ...] = (0.05, 0.05, 0.05, 0.02, 0.02, 0.02)   # N m per sample
    jump_threshold: float = math.radians(0.1)       # rad: a position step no velocity explains
    # What a HEALTHY arm already shows per joint, in standard errors (model error and the
    # residual's correlation in time, beyond white noise): the 99th percentile of |window-mean
    # z-score| of the estimates on healthy training windows (train.py calibrates them).
    offset_floor: tuple[float, ...] = (0.0,) * 6
    gain_floor: tuple[float, ...] = (0.0,) * 6
    # Sensor offset and gain each against healthy (the estimates' correlation) and against each
    # other. Off (the shipped rule, and models before the option): the marginal standard errors
    # against healthy alone, no gain-offset twins. On, trained labels made healthy arms under
    # model error read as F2 (README, "The sensor fit through an onset"): an option, not the default.
    gain_vs_offset: bool = False
    # Where the estimate excludes every offset of the fault model, an offset claim counts as its
    # healthy twin (tracker.py). Off for models whose estimator fits through an onset (before
    # `restart_jump`) or deflates its z-scores by the misfit: their estimate is not the offset.
    offset_rule_out: bool = False
    # The rule-out waits this long (s) after the fit last forgot its past (a restart at an onset,
    # the start of a stream): until then the fit is dominated by the closed loop's settling from
    # the step and a real offset can read half its size, with a small standard error (README,
    # "An offset ruled out too early"). 0: at once (models before it).
    offset_rule_out_settle_s: float = 0.0

    def __post_init__(self) -> None:
        settle = self.offset_rule_out_settle_s
        if isinstance(settle, bool) or not isinstance(settle, (int, float)) or not (math.isfinite(settle)
                                                                                    and settle >= 0):
            raise ValueError(f"observability offset_rule_out_settle_s must be a finite number of seconds >= 0, "
                             f"got {settle!r}")

    def to_dict(self) -> dict:
        return {"z": self.z, "offset_min": self.offset_min, "offset_max": self.offset_max, "kappa_min": self.kappa_min,
                "actuator_gain_min": self.actuator_gain_min, "torque_noise": list(self.torque_noise),
                "jump_threshold": self.jump_threshold, "offset_floor": list(self.offset_floor),
                "gain_floor": list(self.gain_floor), "gain_vs_offset": self.gain_vs_offset,
                "offset_rule_out": self.offset_rule_out, "offset_rule_out_settle_s": self.offset_rule_out_settle_s}

    @classmethod
    def from_dict(cls, d: dict) -> "ObservabilityConfig":
        joints = len(d["torque_noise"])
        flags = {name: d.get(name, False) for name in ("gain_vs_offset", "offset_rule_out")}   # models before: off
        for name, value in flags.items():
            if not isinstance(value, bool):
                raise ValueError(f"observability {name} must be true or false, got {value!r}")
        return cls(float(d["z"]), float(d["offset_min"]), float(d.get("offset_max", math.radians(3.0))),
                   float(d["kappa_min"]), float(d["actuator_gain_min"]),
                   tuple(float(x) for x in d["torque_noise"]), float(d["jump_threshold"]),
                   tuple(float(x) for x in d.get("offset_floor", (0.0,) * joints)),
                   tuple(float(x) for x in d.get("gain_floor", (0.0,) * joints)), **flags,
                   offset_rule_out_settle_s=d.get("offset_rule_out_settle_s", 0.0))   # models before: at once


def hidden_modes(signals: np.ndarray, joint: np.ndarray, commands: np.ndarray | bool,
                 config: ObservabilityConfig, sizes: np.ndarray | None = None) -> np.ndarray:
    """(B, 9) bool per HIDDEN_MODES for windows: signals (B, C, T) of each window's own joint.

    `sizes` (B, 3): the window's true fault sizes |f_b| (rad), kappa, 1 - rho where known
    (training and evaluation: is THIS fault visible?); otherwise the smallest fault of each
    class (the monitor: could a fault of that class hide here?).
    """
    joint = np.asarray(joint, dtype=np.int64)
    offset_min = np.full(joint.shape, config.offset_min)
    kappa_min = np.full(joint.shape, config.kappa_min)
    gain_min = np.full(joint.shape, config.actuator_gain_min)
    if sizes is not None:
        offset_min = np.where(sizes[:, 0] > 0, sizes[:, 0], offset_min)
        kappa_min = np.where(sizes[:, 1] > 0, sizes[:, 1], kappa_min)
        gain_min = np.where(sizes[:, 2] > 0, sizes[:, 2], gain_min)
    n = signals.shape[-1]
    jumped = np.abs(signals[:, SIGNAL["jump"]]).max(axis=-1) > config.jump_threshold
    offset_std = signals[:, SIGNAL["offset_std"]].astype(np.float64)
    gain_std = signals[:, SIGNAL["gain_std"]].astype(np.float64)
    alone = np.ones_like(offset_std)     # the standard error with the other sensor parameter held at zero
    if config.gain_vs_offset:
        alone = np.sqrt(np.clip(1.0 - signals[:, SIGNAL["offset_gain_corr"]].astype(np.float64) ** 2, 0.0, 1.0))
    tau_cmd = signals[:, SIGNAL["tau_cmd"]].astype(np.float64)
    bound = config.z * np.asarray(config.torque_noise)[joint] / math.sqrt(n)
    rms = np.sqrt((tau_cmd ** 2).mean(axis=-1))
    spread = tau_cmd.std(axis=-1)
    present = np.broadcast_to(np.asarray(commands, dtype=bool), joint.shape)
    out = np.zeros((signals.shape[0], len(HIDDEN_MODES)), dtype=bool)
    offset_z = np.maximum(config.z, np.asarray(config.offset_floor)[joint])
    gain_z = np.maximum(config.z, np.asarray(config.gain_floor)[joint])
    offset_error = (offset_std * alone).mean(axis=-1) * offset_z
    marginal_error = offset_std.mean(axis=-1) * offset_z     # the joint's gain free
    out[:, MODE["sensor_offset_after_onset"]] = after_onset = offset_error > offset_min
    out[:, MODE["sensor_offset_largest"]] = (offset_error > config.offset_max) & ~jumped
    out[:, MODE["sensor_offset"]] = after_onset & ~jumped
    if config.offset_rule_out:    # the estimate (rad, misfit 1) and its margin
        estimate = np.abs((signals[:, SIGNAL["offset_z"]] * offset_std).mean(axis=-1))
        settled = True
        if config.offset_rule_out_settle_s > 0:
            settled = signals[:, SIGNAL["fit_age"]].min(axis=-1) >= config.offset_rule_out_settle_s
        out[:, MODE["sensor_offset_ruled_out"]] = (estimate + marginal_error < config.offset_min) & ~jumped & settled
    out[:, MODE["sensor_gain"]] = ((gain_std * alone).mean(axis=-1) * gain_z > kappa_min) & ~jumped
    out[:, MODE["actuator_gain"]] = present & (gain_min * rms < bound)
    out[:, MODE["actuator_gain_vs_offset"]] = present & (gain_min * spread < bound)
    out[:, MODE["actuator"]] = ~present
    if config.gain_vs_offset:
        is_offset = sizes is not None and sizes[:, 0] > 0     # an offset's twin gain, else a gain's twin offset
        out[:, MODE["sensor_gain_vs_offset"]] = np.where(is_offset, marginal_error > offset_min,
                                                         gain_std.mean(axis=-1) * gain_z > kappa_min)
    return out


def _component_class(kind: FaultKind, hidden: np.ndarray, sensor: bool) -> frozenset[FaultKind]:
    """Return the kinds a component could be, given the hidden modes (one window).

    Each hidden mode makes one pair of kinds look alike; the class is the kind and its direct
    twins, not their twins (a gain like an offset, the offset like healthy, is not healthy:
    the gain's own trace may be large). Through healthy it is: a gain and an offset that both
    look healthy look alike.
    """
    same = {kind}
    if sensor:
        offset, gain = hidden[MODE["sensor_offset"]], hidden[MODE["sensor_gain"]]
        pairs = ((offset, FaultKind.HEALTHY, FaultKind.OFFSET), (gain, FaultKind.HEALTHY, FaultKind.GAIN),
                 (hidden[MODE["sensor_gain_vs_offset"]] or (offset and gain), FaultKind.OFFSET, FaultKind.GAIN))
    elif hidden[MODE["actuator"]]:
        return frozenset(FaultKind)
    else:
        pairs = ((hidden[MODE["actuator_gain"]], FaultKind.HEALTHY, FaultKind.GAIN),
                 (hidden[MODE["actuator_gain_vs_offset"]], FaultKind.GAIN, FaultKind.OFFSET))
    for alike, a, b in pairs:
        if alike and kind in (a, b):
            same |= {a, b}
    return frozenset(same)


def ambiguity_set(label: FaultLabel, hidden: np.ndarray) -> tuple[FaultLabel, ...]:
    """Every label indistinguishable from `label` in a window with these hidden modes (label included)."""
    sensor = _component_class(label.sensor, hidden, sensor=True)
    actuator = _component_class(label.actuator, hidden, sensor=False)
    return tuple(other for other in LABELS if other.sensor in sensor and other.actuator in actuator)


def canonical(label: FaultLabel, hidden: np.ndarray) -> FaultLabel:
    """Return the simplest member of label's ambiguity set: what the classifier is trained to say."""
    return min(ambiguity_set(label, hidden),
               key=lambda other: (_RANK[other.actuator] + _RANK[other.sensor], _RANK[other.sensor], other.class_id))


def window_label(label: FaultLabel, hidden: np.ndarray) -> FaultLabel:
    """Return what a window's label counts as once the offsets its data exclude are taken out of it.

    A sensor offset claim (F2, F8) with no onset in the window counts as its healthy twin (F10,
    F6) where even the fault model's largest offset would stay hidden (`sensor_offset_largest`:
    no offset could have shown) or where the window's own estimate excludes every offset of
    the fault model (`sensor_offset_ruled_out`). Every other label is its own. The tracker
    counts windows by it; `evaluate` scores it beside the network's word.
    """
    if label.sensor is FaultKind.OFFSET and hidden[MODE["sensor_offset_largest"]]:
        return canonical(label, hidden)
    if label.sensor is FaultKind.OFFSET and hidden[MODE["sensor_offset_ruled_out"]]:
        return label_for_kinds(FaultKind.HEALTHY, label.actuator)
    return label


def window_labels(labels: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Each window's label (class index) as `window_label` counts it."""
    return _per_window(labels, hidden, window_label)


def set_masks(labels: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """(B, 10) bool: the ambiguity set of each window's label (class indices) under its hidden modes."""
    cache: dict[tuple, np.ndarray] = {}
    out = np.zeros((labels.shape[0], len(LABELS)), dtype=bool)
    for i, (lab, row) in enumerate(zip(labels.tolist(), hidden)):
        key = (lab, *row.tolist())
        mask = cache.get(key)
        if mask is None:
            mask = np.zeros(len(LABELS), dtype=bool)
            mask[[other.index for other in ambiguity_set(LABELS[lab], row)]] = True
            cache[key] = mask
        out[i] = mask
    return out


def canonical_labels(labels: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Each window's label (class index) replaced by its canonical twin."""
    return _per_window(labels, hidden, canonical)


def _per_window(labels: np.ndarray, hidden: np.ndarray, rule) -> np.ndarray:
    """Apply `rule(label, hidden row) -> label` to every window (class indices), once per distinct pair."""
    cache: dict[tuple, int] = {}
    out = np.empty_like(labels)
    for i, (lab, row) in enumerate(zip(labels.tolist(), hidden)):
        key = (lab, *row.tolist())
        if key not in cache:
            cache[key] = rule(LABELS[lab], row).index
        out[i] = cache[key]
    return out


def offset_signatures(robot, poses: int = 2000, seed: int = 0) -> np.ndarray:
    """Return the static-torque signature of the smallest sensor offset, (poses, J) in N m.

    For each sampled pose, the largest change of any joint's static torque that the smallest
    sensor offset (1 degree) of joint j causes: |dg/dq_j| offset_min.

    Poses are uniform within +-0.8 rad of the home pose (the working range of the trajectories);
    the payload is the robot model's. A column of zeros is a joint whose angle never enters the
    dynamics: no residual can see a constant offset there.
    """
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(seed)
    home = np.array([0.0, -0.26179, 1.74532, 0.436, 1.57, 0.0])[: model.nq]
    zero = np.zeros(model.nv)
    out = np.empty((poses, model.nv))
    for k in range(poses):
        q = home + rng.uniform(-0.8, 0.8, model.nq)
        pin.computeRNEADerivatives(model, data, q, zero, zero)
        out[k] = np.abs(data.dtau_dq).max(axis=0) * math.radians(1.0)
    return out
