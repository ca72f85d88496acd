"""Identifying the arm's dynamics from a healthy run, so that model error stops hiding faults.

No arm equals its URDF: link masses, centres of mass and inertias, friction, reflected rotor
inertia and the payload are all a little off, and a model residual computed with the wrong
model shows the difference. A sensor offset of 1-3 degrees changes the torques by tenths of a
N m, which a few percent of model error already exceeds. The dynamics are linear in their
parameters (tau = Y(q, q', q'') theta, Pinocchio's joint torque regressor, plus viscous
friction diag(q') and reflected inertia diag(q'')), so a recording of the healthy arm
determines them by least squares:

    F[tau_meas] ~ F[Y] theta + F[diag(y')] friction + F[diag(y'')] armature

with F the residual front end's low-pass (residuals.py) on both sides and y'' the backward
difference of y', each torque paired with the state and acceleration of the period it drove
as the residual front end pairs them (`torque_lead`, residuals.py). The fit is a ridge
regression toward the nominal values (a prior of
`relative_prior` of each parameter's scale): directions the run does not excite stay at the
URDF's values, which is also where they do not matter for torques like the run's.

`calibrate` (fault_monitor/calibrate.py) runs this on a bag; the monitor and replay take the
result with their `calibration` parameter/option; dataset generation identifies every
episode's plant from its own healthy calibration run (sim_joint/generate_dataset.py).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.signal import lfilter

from fault_monitor.residuals import (DEFAULT_BANDWIDTH, SAMPLE_PERIOD_S, TORQUE_LEADS, WARM_UP_SAMPLES,
                                     ResidualConfig, is_torque_lead)
from fault_monitor.robot_model import RobotModel, RobotModelError

FORMAT = "fault_monitor.calibration/1"
BODY_PARAMETERS = 10                 # Pinocchio's dynamic parameters of one body: m, m c (3), I (6)
MASS_FLOOR, MOMENT_FLOOR, INERTIA_FLOOR = 0.3, 0.03, 0.003   # kg, kg m, kg m^2: prior scale floors


@dataclass(frozen=True)
class IdentificationConfig:
    bandwidth: float = DEFAULT_BANDWIDTH
    decimate: int = 5                 # every n-th filtered sample enters the fit
    relative_prior: float = 0.15      # prior standard deviation, relative to each parameter's scale
    torque_noise: tuple[float, ...] = (0.05, 0.05, 0.05, 0.02, 0.02, 0.02)
    torque_lead: int = 0              # as the residual front end's (residuals.py)


@dataclass
class Calibration:
    """Identified parameters of one arm, and how well they explain the run they came from."""

    inertial: np.ndarray              # (10 x bodies,) Pinocchio dynamic parameters, payload included
    friction: np.ndarray              # (J,) N m s / rad
    armature: np.ndarray              # (J,) kg m^2
    joints: tuple[str, ...]
    samples: int
    rms_nominal: list[float] = field(default_factory=list)     # per joint, N m, on the run (filtered)
    rms_identified: list[float] = field(default_factory=list)
    source: str = ""
    torque_lead: int = 0              # the pairing it was identified with (residuals.py); the monitor's must match

    def to_dict(self) -> dict:
        return {"format": FORMAT, "joints": list(self.joints), "inertial": self.inertial.tolist(),
                "friction": self.friction.tolist(), "armature": self.armature.tolist(), "samples": self.samples,
                "rms_nominal": self.rms_nominal, "rms_identified": self.rms_identified, "source": self.source,
                "torque_lead": self.torque_lead}

    @classmethod
    def from_dict(cls, d: dict, where: str = "calibration") -> "Calibration":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise RobotModelError(f"{where}: not a fault_monitor calibration (format {FORMAT!r} expected)")
        try:
            out = cls(np.asarray(d["inertial"], dtype=np.float64), np.asarray(d["friction"], dtype=np.float64),
                      np.asarray(d["armature"], dtype=np.float64), tuple(d["joints"]), int(d["samples"]),
                      list(d.get("rms_nominal", [])), list(d.get("rms_identified", [])), str(d.get("source", "")),
                      d.get("torque_lead", 0))     # files before the option: 0
        except (KeyError, TypeError, ValueError) as exc:
            raise RobotModelError(f"{where}: unreadable calibration ({exc!r})") from None
        if not is_torque_lead(out.torque_lead):
            raise RobotModelError(f"{where}: calibration torque_lead must be one of {TORQUE_LEADS}, "
                                  f"got {out.torque_lead!r}")
        values = np.concatenate([out.inertial, out.friction, out.armature])
        if not np.all(np.isfinite(values)) or out.inertial.size != BODY_PARAMETERS * len(out.joints):
            raise RobotModelError(f"{where}: calibration values must be finite, {BODY_PARAMETERS} per body")
        return out

    @classmethod
    def from_array(cls, values: np.ndarray, joints: tuple[str, ...], source: str = "") -> "Calibration":
        """From the dataset's flat layout: inertial parameters, friction, armature."""
        j, values = len(joints), np.asarray(values, dtype=np.float64)
        cut = BODY_PARAMETERS * j
        return cls(values[:cut], values[cut: cut + j], values[cut + j: cut + 2 * j], tuple(joints), 0, source=source)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "Calibration":
        try:
            return cls.from_dict(json.loads(Path(path).read_text()), str(path))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise RobotModelError(f"{path}: cannot read the calibration ({exc})") from None


def nominal_parameters(robot: RobotModel) -> np.ndarray:
    model = robot.model
    return np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])


def _prior_scale(robot: RobotModel, config: IdentificationConfig) -> np.ndarray:
    theta = nominal_parameters(robot).reshape(-1, BODY_PARAMETERS)
    floors = np.array([MASS_FLOOR] + [MOMENT_FLOOR] * 3 + [INERTIA_FLOOR] * 6)
    scale = np.maximum(np.abs(theta), floors[None, :]).ravel()
    joint_scale = np.concatenate([np.maximum(robot.friction, 0.1), np.maximum(robot.model.armature, 0.01)])
    return config.relative_prior * np.concatenate([scale, joint_scale])


def _paired(y: np.ndarray, yd: np.ndarray, tau: np.ndarray, torque_lead: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(y, y', y'', tau) of each period, the torque with the state and backward-difference acceleration it drove."""
    acc = np.diff(yd, axis=0) / SAMPLE_PERIOD_S       # the period ending at sample k >= 1
    if torque_lead:      # tau_(k-1) drove it, from the state at k-1
        return y[:-1], yd[:-1], acc, tau[:-1]
    return y, yd, np.vstack([np.zeros((1, y.shape[1])), acc]), tau   # sample 0 falls in the filter's warm-up


def _filtered_regressors(robot: RobotModel, y: np.ndarray, yd: np.ndarray, acc: np.ndarray,
                         config: IdentificationConfig) -> np.ndarray:
    """(T / decimate, J, P) regressor of every sample, low-passed (_smooth) like the torques."""
    model, data = robot.model, robot.model.createData()
    n, j = y.shape
    rows = np.zeros((n, j, BODY_PARAMETERS * j + 2 * j))
    for k in range(n):
        rows[k, :, : BODY_PARAMETERS * j] = pin.computeJointTorqueRegressor(model, data, y[k], yd[k], acc[k])
    rows[:, np.arange(j), BODY_PARAMETERS * j + np.arange(j)] = yd
    rows[:, np.arange(j), BODY_PARAMETERS * j + j + np.arange(j)] = acc
    return _smooth(rows.reshape(n, -1), config).reshape(-1, *rows.shape[1:])


def _smooth(x: np.ndarray, config: IdentificationConfig) -> np.ndarray:
    """Smooth both sides of the fit alike.

    A boxcar over `decimate` samples, every `decimate`-th kept, then the residual's first-order
    low-pass at that rate (five times cheaper than at 1 kHz).
    """
    k = config.decimate
    x = x[WARM_UP_SAMPLES: WARM_UP_SAMPLES + (len(x) - WARM_UP_SAMPLES) // k * k]
    boxed = x.reshape(-1, k, x.shape[1]).mean(axis=1)
    alpha = 1.0 - math.exp(-config.bandwidth * SAMPLE_PERIOD_S * k)
    out = lfilter([alpha], [1.0, alpha - 1.0], boxed, axis=0)
    return out[WARM_UP_SAMPLES // k:]     # the filter's own start-up


def identify(robot: RobotModel, segments: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
             config: IdentificationConfig = IdentificationConfig(), source: str = "") -> Calibration:
    """Fit the dynamics to HEALTHY runs.

    Segments of (y, yd, tau) (T, J) sensed position, velocity, measured torque, each a
    contiguous stretch (filtered on its own).
    """
    phis, targets = [], []
    for y, yd, tau in segments:
        y, yd, tau = (np.asarray(a, dtype=np.float64) for a in (y, yd, tau))
        if y.shape[0] < 10 * WARM_UP_SAMPLES:
            continue
        y, yd, acc, tau = _paired(y, yd, tau, config.torque_lead)
        phis.append(_filtered_regressors(robot, y, yd, acc, config))
        targets.append(_smooth(tau, config))
    if not phis:
        raise RobotModelError(f"identification needs a stretch of at least {10 * WARM_UP_SAMPLES} samples")
    phi, target = np.concatenate(phis), np.concatenate(targets)
    n, j = sum(s[0].shape[0] for s in segments), target.shape[1]
    weight = 1.0 / np.asarray(config.torque_noise, dtype=np.float64)[None, :, None]
    white = phi * weight
    prior = np.concatenate([nominal_parameters(robot), robot.friction, np.asarray(robot.model.armature)])
    ridge = np.diag(1.0 / _prior_scale(robot, config) ** 2)
    info = np.einsum("tia,tib->ab", white, white) + ridge
    rhs = np.einsum("tia,ti->a", white, target * weight[:, :, 0]) + ridge @ prior
    theta = np.linalg.solve(info, rhs)
    before = target - np.einsum("tia,a->ti", phi, prior)
    after = target - np.einsum("tia,a->ti", phi, theta)
    cut = BODY_PARAMETERS * j
    return Calibration(theta[:cut], theta[cut: cut + j], theta[cut + j:], robot.joints, n,
                       np.sqrt((before ** 2).mean(axis=0)).round(5).tolist(),
                       np.sqrt((after ** 2).mean(axis=0)).round(5).tolist(), source, config.torque_lead)


def check_pairing(calibration: Calibration, residual: ResidualConfig, where: str = "calibration") -> None:
    """Refuse a calibration identified with another pairing of torque and state than the model's residuals use."""
    if calibration.torque_lead != residual.torque_lead:
        raise RobotModelError(f"{where}: identified with torque_lead {calibration.torque_lead}, the model pairs torque "
                              f"and state with torque_lead {residual.torque_lead} (residuals.py): rerun calibrate "
                              f"--torque-lead {residual.torque_lead}")


def calibrated(robot: RobotModel, calibration: Calibration) -> RobotModel:
    """Return the robot model with the identified parameters (the URDF's kinematics kept)."""
    if tuple(calibration.joints) != tuple(robot.joints):
        raise RobotModelError(f"{calibration.source or 'calibration'}: made for joints {list(calibration.joints)}, "
                              f"not {list(robot.joints)}")
    model = robot.model.copy()
    for body in range(1, model.njoints):
        params = calibration.inertial[(body - 1) * BODY_PARAMETERS: body * BODY_PARAMETERS]
        model.inertias[body] = pin.Inertia.FromDynamicParameters(params)
    model.armature[:] = calibration.armature
    out = RobotModel(model=model, joints=robot.joints, parameters=robot.parameters, torque_limit=robot.torque_limit,
                     source=f"{robot.source}, identified ({calibration.source or 'calibration'})",
                     identified=calibration.source or "calibration")
    out.friction = calibration.friction.copy()
    return out
