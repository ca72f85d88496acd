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

The standard errors assume the fit's small-error model holds. A gross fault (a frozen
encoder, a large gain) breaks it: its residual is far from linear in the parameters, the
fit's reduced chi-square rises by orders of magnitude, and every other joint's estimate
moves by many of its nominal standard errors. With `misfit_scaling` the estimator reports
`misfit` = sqrt(max(1, reduced chi-square)) of the same weighted fit (1 while the model
holds: healthy, actuator and small sensor faults), by which the z-scores are deflated, so
a healthy joint beside a failed sensor no longer shows a 100-sigma "offset".

A sensor fault starts with a step of the position stream (an offset's f_b, a gain's
(lambda - 1) q) while the fit still remembers the healthy samples before it. Fitted through
that change, the constant-parameter model can split the step between offset and gain for one
or two time constants: an offset may read as a gain, a gain as an offset, with large z-scores
(bench/bench_sensor_onset.py counts how often). With `restart_jump` (rad) the fit forgets
everything before a sample whose position step no velocity explains (residuals.py's `jump`)
exceeds it on any joint, so it describes the arm since the change; its standard errors
return to the prior there and shrink as the new samples come in.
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
    misfit_scaling: bool = False              # deflate z-scores by the fit's misfit (models before it: off)
    restart_jump: float = 0.0                 # rad: forget the past at a larger position step (0: never)

    def __post_init__(self) -> None:
        if not (self.time_constant_s > SAMPLE_PERIOD_S and math.isfinite(self.time_constant_s)):
            raise ValueError(f"estimator time constant must exceed one sample, got {self.time_constant_s}")
        if not (self.offset_prior > 0 and self.gain_prior > 0 and self.solve_every >= 1):
            raise ValueError("estimator priors must be > 0 and solve_every >= 1")
        if not (math.isfinite(self.restart_jump) and self.restart_jump >= 0):
            raise ValueError(f"estimator restart_jump must be a finite angle >= 0 rad, got {self.restart_jump}")

    @property
    def estimate_is_the_offset(self) -> bool:
        """The estimate describes the arm since the latest onset, unscaled: what the offset rule-out reads."""
        return self.restart_jump > 0 and not self.misfit_scaling

    def to_dict(self) -> dict:
        return {"time_constant_s": self.time_constant_s, "offset_prior": self.offset_prior,
                "gain_prior": self.gain_prior, "solve_every": self.solve_every, "misfit_scaling": self.misfit_scaling,
                "restart_jump": self.restart_jump}

    @classmethod
    def from_dict(cls, d: dict) -> "EstimatorConfig":
        misfit_scaling = d.get("misfit_scaling", False)
        if not isinstance(misfit_scaling, bool):
            raise ValueError(f"estimator misfit_scaling must be true or false, got {misfit_scaling!r}")
        return cls(float(d["time_constant_s"]), float(d["offset_prior"]), float(d["gain_prior"]),
                   int(d["solve_every"]), misfit_scaling, float(d.get("restart_jump", 0.0)))   # before it: never


@dataclass
class SensorEstimates:
    """(T, J) per sample: offset (rad) and kappa estimates of every joint's sensor, with standard errors.

    Also each single-fault hypothesis's signed z-score (offset_single, gain_single: the fit
    with that one parameter alone, whose square is the hypothesis's likelihood-ratio statistic:
    the largest one names the joint, where the joint fit can split a fault between neighbours),
    and `misfit`, the factor every z-score is to be divided by (1 without misfit_scaling; the
    same for all joints, kept per joint so that it travels like the other streams). The
    standard errors are the fit's information alone: observability.py reads them, with
    `offset_gain_corr`, the correlation of each joint's own offset and gain estimates. The
    standard errors are marginal (every other parameter free): whether an offset can be told
    from SOME gain. With the correlation rho, std * sqrt(1 - rho^2) is the standard error with
    the joint's other sensor parameter held at zero: whether it can be told from healthy. A
    joint whose angle barely moves has rho near +-1: its gain reads as an offset. `fit_age` (s)
    is how long the fit has gathered samples since it last forgot its past (a reset or a
    restart; the same for every joint): right after a restart the fit is still dominated by the
    closed loop's settling from the step, which its offset regressor (the static torque's
    derivative) does not model, and its estimate may be confidently wrong (observability.py).
    """

    offset: np.ndarray
    offset_std: np.ndarray
    gain: np.ndarray
    gain_std: np.ndarray
    offset_single: np.ndarray
    gain_single: np.ndarray
    misfit: np.ndarray
    offset_gain_corr: np.ndarray
    fit_age: np.ndarray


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
        self._energy = 0.0          # weighted sum of squared residuals
        self._rows = 0.0            # weighted number of residual rows
        self._held = (np.zeros(n), self._prior_std.copy(), 1.0, np.zeros(self.joints))
        self.restarts = 0           # times the fit forgot its past at a position step
        self._fit_samples = 0       # samples gathered since the fit last forgot its past

    def update(self, offset_regressor: np.ndarray, gain_regressor: np.ndarray, residual: np.ndarray,
               jump: np.ndarray | None = None) -> SensorEstimates:
        """Regressors (T, J_residual, J_fault) and the residual (T, J), all whitened; jump (T, J) rad."""
        t, j = residual.shape
        phi = np.concatenate([offset_regressor, gain_regressor], axis=2)           # (T, J, 2J)
        info = np.einsum("tia,tib->tab", phi, phi).reshape(t, -1)
        rhs = np.einsum("tia,ti->ta", phi, residual)
        restarts = np.zeros(0, dtype=np.int64)
        if jump is not None and self.config.restart_jump > 0:
            restarts = np.flatnonzero(np.abs(jump).max(axis=1) > self.config.restart_jump)
        info = self._decayed_sum(info, self._info.reshape(-1), restarts)
        rhs = self._decayed_sum(rhs, self._rhs, restarts)
        scaled = self.config.misfit_scaling
        if scaled:
            energy = self._decayed_sum(np.einsum("ti,ti->t", residual, residual), np.array(self._energy), restarts)
            active = j * np.any(residual != 0.0, axis=1)    # warm-up rows carry no weight (residuals.py)
            rows = self._decayed_sum(active.astype(np.float64), np.array(self._rows), restarts)
        every = self.config.solve_every
        due = np.flatnonzero((self.samples + np.arange(t)) % every == 0)
        theta = np.empty((t, 2 * j))
        std = np.empty((t, 2 * j))
        misfit = np.empty(t)
        corr = np.empty((t, j))
        diagonal = info.reshape(t, 2 * j, 2 * j)[:, np.arange(2 * j), np.arange(2 * j)] + np.diag(self._ridge)
        single = rhs / np.sqrt(diagonal)
        if due.size:
            fisher = info[due].reshape(-1, 2 * j, 2 * j)
            cov = np.linalg.inv(fisher + self._ridge)
            solved = np.einsum("kab,kb->ka", cov, rhs[due])
            solved_std = np.sqrt(np.einsum("kaa->ka", cov))
            own = np.arange(j)
            solved_corr = cov[:, own, own + j] / (solved_std[:, :j] * solved_std[:, j:])
            solved_misfit = np.ones(due.size)
            if scaled:  # weighted residual sum of squares of the fit: e - 2 theta.b + theta.P.theta
                rss = energy[due] - 2.0 * np.einsum("ka,ka->k", solved, rhs[due]) \
                    + np.einsum("ka,kab,kb->k", solved, fisher, solved)
                dof = np.maximum(rows[due] - 2 * j, 1.0)
                solved_misfit = np.sqrt(np.maximum(1.0, rss / dof))
        previous = 0
        held = self._held
        outputs = (theta, std, misfit, corr)
        for k, row in enumerate(due):  # sample-and-hold between solves
            for out, value in zip(outputs, held):
                out[previous:row] = value
            held = (solved[k], solved_std[k], solved_misfit[k], solved_corr[k])
            previous = row
        for out, value in zip(outputs, held):
            out[previous:] = value
        self._held = held
        self._info = info[-1].reshape(2 * j, 2 * j).copy()
        self._rhs = rhs[-1].copy()
        if scaled:
            self._energy, self._rows = float(energy[-1]), float(rows[-1])
        self.samples += t
        self.restarts += int(restarts.size)
        misfit = np.repeat(misfit[:, None], j, axis=1)
        age = self._fit_ages(t, restarts)
        return SensorEstimates(theta[:, :j], std[:, :j], theta[:, j:], std[:, j:], single[:, :j] / misfit,
                               single[:, j:] / misfit, misfit, corr,
                               np.repeat((age * SAMPLE_PERIOD_S)[:, None], j, axis=1))

    def _fit_ages(self, t: int, restarts: np.ndarray) -> np.ndarray:
        """(T,) samples in the fit at each of the next t samples: counted from 1 at a restart, carried otherwise."""
        index = np.arange(t)
        latest = np.full(t, -1)
        latest[restarts] = restarts
        latest = np.maximum.accumulate(latest)
        age = np.where(latest >= 0, index - latest + 1, self._fit_samples + index + 1)
        self._fit_samples = int(age[-1]) if t else self._fit_samples
        return age

    def _decayed_sum(self, x: np.ndarray, state: np.ndarray, restarts: np.ndarray) -> np.ndarray:
        """Exponentially weighted running sum of x along time from `state`, forgotten before each restart."""
        mu = self._mu
        out = np.empty_like(x)
        begin, carried = 0, state
        for end in [*restarts.tolist(), x.shape[0]]:
            if end > begin:
                out[begin:end], _ = lfilter([1.0], [1.0, -mu], x[begin:end], axis=0,
                                            zi=np.reshape(mu * carried, (1, *x.shape[1:])))
                carried = out[end - 1]
            if end < x.shape[0]:
                carried = np.zeros_like(carried)
            begin = end
        return out
