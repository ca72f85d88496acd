"""Which joint's sensor is wrong, and by how much: a running least-squares fit on r_m.

A sensor error dq on joint j appears in the model residual r_m (residuals.py) as
dtau/dq_j dq_j (plus velocity and inertia terms for a gain). With every joint's offset
regressor O_j and gain regressor G_j (the columns, whitened by each residual's noise), the
model residual over recent samples is fitted as

    r_m(t) ~ sum_j O_j(t) offset_j + G_j(t) kappa_j           (kappa = 1/lambda - 1)

by exponentially weighted ridge least squares (time constant `time_constant_s`): the
information P = sum mu^(t-s) Phi^T Phi and b = sum mu^(t-s) Phi^T r are filtered sample
by sample, and theta = (P + Lambda)^-1 b is solved every `solve_every` samples (held in
between). Lambda is a prior on the fault sizes, so a direction the data never excite (an
offset on a joint whose angle does not enter the dynamics) keeps its estimate at 0 and its
standard error at the prior: the estimator itself reports what it cannot see. Fitting all
joints together is what stops a neighbour's fault being read as this joint's (their
regressors overlap through the inertia and gravity coupling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

SAMPLE_PERIOD_S = 1e-3


@dataclass(frozen=True)
class EstimatorConfig:
    time_constant_s: float = 0.5
    offset_prior: float = math.radians(5.0)   # prior standard deviation of an offset, rad
    gain_prior: float = 0.5                   # prior standard deviation of kappa
    solve_every: int = 10

    def __post_init__(self) -> None:
        if not (self.time_constant_s > SAMPLE_PERIOD_S and math.isfinite(self.time_constant_s)):
            raise ValueError(f"estimator time constant must exceed one sample, got {self.time_constant_s}")
        if not (self.offset_prior > 0 and self.gain_prior > 0 and self.solve_every >= 1):
            raise ValueError("estimator priors must be > 0 and solve_every >= 1")

    def to_dict(self) -> dict:
        return {"time_constant_s": self.time_constant_s, "offset_prior": self.offset_prior,
                "gain_prior": self.gain_prior, "solve_every": self.solve_every}

    @classmethod
    def from_dict(cls, d: dict) -> "EstimatorConfig":
        return cls(float(d["time_constant_s"]), float(d["offset_prior"]), float(d["gain_prior"]),
                   int(d["solve_every"]))


@dataclass
class SensorEstimates:
    """(T, J) per sample: offset (rad) and kappa estimates of every joint's sensor, with standard errors.

    Also each single-fault hypothesis's signed z-score (offset_single, gain_single: the fit
    with that one parameter alone, whose square is the hypothesis's likelihood-ratio statistic:
    the largest one names the joint, where the joint fit can split a fault between neighbours).
    """

    offset: np.ndarray
    offset_std: np.ndarray
    gain: np.ndarray
    gain_std: np.ndarray
    offset_single: np.ndarray
    gain_single: np.ndarray


class SensorFaultEstimator:
    """Exponentially weighted ridge fit of every joint's sensor offset and gain; state carried."""

    def __init__(self, joints: int, config: EstimatorConfig = EstimatorConfig()) -> None:
        self.joints = joints
        self.config = config
        self._mu = math.exp(-SAMPLE_PERIOD_S / config.time_constant_s)
        prior = np.concatenate([np.full(joints, config.offset_prior), np.full(joints, config.gain_prior)])
        self._ridge = np.diag(1.0 / prior ** 2)
        self._prior_std = prior
        self.reset()

    def reset(self) -> None:
        n = 2 * self.joints
        self.samples = 0
        self._info = np.zeros((n, n))
        self._rhs = np.zeros(n)
        self._held = (np.zeros(n), self._prior_std.copy())

    def update(self, offset_regressor: np.ndarray, gain_regressor: np.ndarray, residual: np.ndarray
               ) -> SensorEstimates:
        """Regressors (T, J_residual, J_fault) and the residual (T, J), all whitened."""
        t, j = residual.shape
        phi = np.concatenate([offset_regressor, gain_regressor], axis=2)           # (T, J, 2J)
        info = np.einsum("tia,tib->tab", phi, phi).reshape(t, -1)
        rhs = np.einsum("tia,ti->ta", phi, residual)
        mu = self._mu
        info, _ = lfilter([1.0], [1.0, -mu], info, axis=0, zi=(mu * self._info.reshape(1, -1)))
        rhs, _ = lfilter([1.0], [1.0, -mu], rhs, axis=0, zi=(mu * self._rhs)[None, :])
        every = self.config.solve_every
        due = np.flatnonzero((self.samples + np.arange(t)) % every == 0)
        theta = np.empty((t, 2 * j))
        std = np.empty((t, 2 * j))
        diagonal = info.reshape(t, 2 * j, 2 * j)[:, np.arange(2 * j), np.arange(2 * j)] + np.diag(self._ridge)
        single = rhs / np.sqrt(diagonal)
        if due.size:
            cov = np.linalg.inv(info[due].reshape(-1, 2 * j, 2 * j) + self._ridge)
            solved = np.einsum("kab,kb->ka", cov, rhs[due])
            solved_std = np.sqrt(np.einsum("kaa->ka", cov))
        previous = 0
        held_theta, held_std = self._held
        for k, row in enumerate(due):  # sample-and-hold between solves
            theta[previous:row], std[previous:row] = held_theta, held_std
            held_theta, held_std = solved[k], solved_std[k]
            previous = row
        theta[previous:], std[previous:] = held_theta, held_std
        self._held = (held_theta, held_std)
        self._info = info[-1].reshape(2 * j, 2 * j).copy()
        self._rhs = rhs[-1].copy()
        self.samples += t
        return SensorEstimates(theta[:, :j], std[:, :j], theta[:, j:], std[:, j:], single[:, :j], single[:, j:])
