"""The residual front end: analytical redundancy per joint, sample by sample.

Fault model (README): the sensor reads y = lambda q + f_b, the actuator delivers
tau = rho tau_cmd + f_a, which the joint torque sensor measures (tau_meas). Two families of
residuals separate the two halves of the joint:

  r_a = tau_meas - tau_cmd = (rho - 1) tau_cmd + f_a
        the actuator residual: zero unless the actuator is faulty, untouched by sensor
        faults and by the neighbours (their faults change tau_cmd and tau_meas equally);
  r_m = F[ tau_meas - RNEA(y, y', y'') - friction(y') ]
        the model residual: the arm obeys its dynamics at the TRUE state under the MEASURED
        torque, so r_m is zero unless the sensor is faulty (or the model is wrong),
        whatever the actuator does. F is a first-order low-pass (bandwidth `bandwidth`,
        default 50 1/s) applied to the whole torque difference, which is what a
        generalized-momentum observer computes without its C^T q' term; y'' is the backward
        difference of y' and F removes the noise that differencing adds.

and per joint:
  jump  = y_k - y_(k-1) - dt (y'_k + y'_(k-1)) / 2: a position step no velocity explains
          (the onset of a sensor offset or gain; zero for a healthy encoder, up to its
          quantisation);
  offset, gain: estimates of a sensor fault ON EACH JOINT from r_m, with their standard
          errors (sensor_estimator.py). A small error dq_j of joint j's sensor shows in
          r_m as the column j of the dynamics' Jacobian times dq_j: an offset is
          dq_j = const (regressor dtau/dq_j), a gain y = lambda q is dq_j = kappa y_j with
          kappa = 1/lambda - 1 (regressor dtau/dq_j y_j + dtau/dv_j y'_j + M_j y''_j). All
          joints' offsets and gains are fitted together, so a neighbour's fault is not
          read as this joint's; where a regressor vanishes (shoulder_joint's angle never
          enters the dynamics) the standard error stays at its prior: no trace, which is
          what observability.py computes from.

Timing (`torque_lead`): the backward difference y''_k = (y'_k - y'_(k-1)) / dt is the mean
acceleration over the period that ENDS at sample k. A torque sensor or a motor current read
with the encoder reports the torque that acted over that period: torque_lead 0, the default,
pairs them as they come. A stream whose effort at k is the torque applied FROM k on (a
driver that echoes its command as effort, and this project's simulator, whose tau_meas is
the delivered torque of the step it starts) leads the state by one sample: torque_lead 1
pairs tau_(k-1) with the state and acceleration of that period, so every residual output
at k describes sample k-1 (1 ms late). README, "Timing: which torque drove which motion",
has both measured.

`ResidualFilter.process` takes consecutive samples of one contiguous stretch of
/joint_states and carries its state to the next call, so a block of any size gives the same
values as sample by sample; `reset()` starts a new stretch (after a gap or a restart).
Dataset windows, training, the monitor and replay all call it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin
from scipy.signal import lfilter

from fault_monitor.robot_model import RobotModel
from fault_monitor.sensor_estimator import EstimatorConfig, SensorEstimates, SensorFaultEstimator

SAMPLE_PERIOD_S = 1e-3
DEFAULT_BANDWIDTH = 50.0            # 1/s: the residual filter's bandwidth (8 Hz)
JACOBIAN_EVERY = 10                 # samples between evaluations of the dynamics' Jacobian
WARM_UP_SAMPLES = 60                # three filter time constants before a residual counts
TORQUE_LEADS = (0, 1)
RESIDUAL_FIELDS = ("r_m", "jump", "offset", "offset_std", "gain", "gain_std", "offset_single", "gain_single",
                   "misfit", "offset_gain_corr", "fit_age")


def is_torque_lead(value: object) -> bool:
    """Whether a value read from a file is a torque_lead: an int (not a bool, not 1.0) in TORQUE_LEADS."""
    return type(value) is int and value in TORQUE_LEADS


@dataclass(frozen=True)
class ResidualConfig:
    bandwidth: float = DEFAULT_BANDWIDTH
    noise: tuple[float, ...] = (0.03, 0.03, 0.03, 0.01, 0.01, 0.01)  # r_m noise per joint (N m), for whitening
    estimator: EstimatorConfig = EstimatorConfig()
    torque_lead: int = 0    # samples by which the effort stream leads the state it drives (see above)

    def __post_init__(self) -> None:
        if self.torque_lead not in TORQUE_LEADS:
            raise ValueError(f"residual torque_lead must be one of {TORQUE_LEADS} samples, got {self.torque_lead!r}")
        if not (np.isfinite(self.bandwidth) and 0 < self.bandwidth * SAMPLE_PERIOD_S < 1):
            raise ValueError(f"residual bandwidth must lie in (0, {1 / SAMPLE_PERIOD_S:g}) 1/s, got {self.bandwidth}")
        if not all(np.isfinite(x) and x > 0 for x in self.noise):
            raise ValueError(f"residual noise levels must be finite and > 0, got {list(self.noise)}")

    def to_dict(self) -> dict:
        return {"bandwidth": self.bandwidth, "noise": list(self.noise), "estimator": self.estimator.to_dict(),
                "torque_lead": self.torque_lead}

    @classmethod
    def from_dict(cls, d: dict) -> "ResidualConfig":
        lead = d.get("torque_lead", 0)     # models before it: 0
        if isinstance(lead, bool) or not isinstance(lead, int):
            raise ValueError(f"residual torque_lead must be an integer number of samples, got {lead!r}")
        return cls(bandwidth=float(d["bandwidth"]), noise=tuple(float(x) for x in d["noise"]),
                   estimator=EstimatorConfig.from_dict(d["estimator"]), torque_lead=lead)


@dataclass
class ResidualBlock(SensorEstimates):
    """Per-sample outputs (T, J) of `ResidualFilter.process`: the sensor estimates, r_m, jump, and `valid` (T,)."""

    r_m: np.ndarray
    jump: np.ndarray
    valid: np.ndarray        # warmed up


class ResidualFilter:
    """Residuals of one robot over a contiguous stream; state carried between calls."""

    def __init__(self, robot: RobotModel, config: ResidualConfig = ResidualConfig()) -> None:
        if len(config.noise) != len(robot.joints):
            raise ValueError(f"residual noise has {len(config.noise)} values for {len(robot.joints)} joints")
        self.robot = robot
        self.config = config
        self._data = robot.model.createData()
        self._alpha = 1.0 - float(np.exp(-config.bandwidth * SAMPLE_PERIOD_S))
        self._inv_sigma = 1.0 / np.asarray(config.noise, dtype=np.float64)
        self.estimator = SensorFaultEstimator(len(robot.joints), config.estimator)
        self.reset()

    def reset(self) -> None:
        j = len(self.robot.joints)
        self.samples = 0
        self._last_y = np.zeros(j)
        self._last_yd = np.zeros(j)
        self._last_tau = np.zeros(j)
        self._filtered = np.zeros(j)        # F[...] state: r_m of the previous sample
        self._acc_filtered = np.zeros(j)    # F[y''] state
        self._jacobians: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._since_jacobian = 0
        self.estimator.reset()

    def process(self, y: np.ndarray, yd: np.ndarray, tau: np.ndarray) -> ResidualBlock:
        """Residuals of the next T samples: y, yd, tau (T, J) float64 sensed position, velocity, torque."""
        y = y_in = np.asarray(y, dtype=np.float64)
        yd = yd_in = np.asarray(yd, dtype=np.float64)
        tau = tau_in = np.asarray(tau, dtype=np.float64)
        n, j = y.shape
        prev_y = np.vstack([self._last_y if self.samples else y[:1], y[:-1]])
        prev_yd = np.vstack([self._last_yd if self.samples else yd[:1], yd[:-1]])
        jump = y - prev_y - 0.5 * SAMPLE_PERIOD_S * (yd + prev_yd)
        acc = (yd - prev_yd) / SAMPLE_PERIOD_S
        if self.config.torque_lead:   # the period's torque came one sample earlier: its start's state with it
            tau = np.vstack([self._last_tau if self.samples else tau[:1], tau[:-1]])
            y, yd = prev_y, prev_yd
        model_torque, dq, dv, inertia = self._dynamics(y, yd, acc)
        r_m = self._low_pass(tau - model_torque - self.robot.friction * yd, "_filtered")
        acc_f = self._low_pass(acc, "_acc_filtered")
        gain_regressor = (dq * y[:, None, :] + dv * yd[:, None, :] + inertia * acc_f[:, None, :])
        gain_regressor[:, np.arange(j), np.arange(j)] += self.robot.friction * yd
        valid = (self.samples + np.arange(n)) >= WARM_UP_SAMPLES
        # the filter's own start-up is not the arm's: those samples carry no weight in the fit
        white = self._inv_sigma[None, :, None] * valid[:, None, None]
        est = self.estimator.update(dq * white, gain_regressor * white, r_m * self._inv_sigma[None, :] * valid[:, None],
                                    jump * valid[:, None])
        self.samples += n
        self._last_y, self._last_yd, self._last_tau = y_in[-1].copy(), yd_in[-1].copy(), tau_in[-1].copy()
        return ResidualBlock(**{f.name: getattr(est, f.name) for f in fields(SensorEstimates)}, r_m=r_m, jump=jump,
                             valid=valid)

    def _low_pass(self, x: np.ndarray, state: str) -> np.ndarray:
        """First-order low-pass along time, continuing from the state attribute `state`."""
        a = self._alpha
        previous = getattr(self, state)  # zero at the start of a stretch (reset)
        out, _ = lfilter([a], [1.0, a - 1.0], x, axis=0, zi=((1.0 - a) * previous)[None, :])
        setattr(self, state, out[-1].copy())
        return out

    def _dynamics(self, y: np.ndarray, yd: np.ndarray, acc: np.ndarray):
        """RNEA torque per sample; the Jacobians dtau/dq, dtau/dv and M every JACOBIAN_EVERY samples (held)."""
        model, data = self.robot.model, self._data
        n, j = y.shape
        torque = np.empty((n, j))
        dq = np.empty((n, j, j))
        dv = np.empty((n, j, j))
        inertia = np.empty((n, j, j))
        rnea = pin.rnea
        held = self._jacobians
        since = self._since_jacobian
        for k in range(n):
            torque[k] = rnea(model, data, y[k], yd[k], acc[k])
            if held is None or since >= JACOBIAN_EVERY:
                pin.computeRNEADerivatives(model, data, y[k], yd[k], np.zeros(j))
                m = np.triu(data.M)
                held = (data.dtau_dq.copy(), data.dtau_dv.copy(), m + np.triu(m, 1).T)
                since = 0
            since += 1
            dq[k], dv[k], inertia[k] = held
        self._jacobians, self._since_jacobian = held, since
        return torque, dq, dv, inertia
