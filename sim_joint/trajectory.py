"""Sinusoidal joint references q_ref = offset + A sin(2 pi f t + phase), per joint."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from sim_joint.robot import ACCELERATION_LIMIT, HOME, NUM_JOINTS

# Defaults: around the home pose, peak speed <= 0.6 rad/s and peak acceleration
# <= 1.6 rad/s^2, well inside the 1.3-1.5 rad/s and 25-30 rad/s^2 limits.
DEFAULT_AMPLITUDE = (0.30, 0.25, 0.25, 0.30, 0.30, 0.40)
DEFAULT_FREQUENCY = (0.20, 0.25, 0.30, 0.25, 0.30, 0.20)
DEFAULT_PHASE = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5)


@dataclass(frozen=True)
class SineTrajectory:
    amplitude: tuple[float, ...] = DEFAULT_AMPLITUDE   # rad
    frequency: tuple[float, ...] = DEFAULT_FREQUENCY   # Hz
    phase: tuple[float, ...] = DEFAULT_PHASE           # rad
    offset: tuple[float, ...] = field(default_factory=lambda: tuple(float(x) for x in HOME))  # rad

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency", "phase", "offset"):
            values = getattr(self, name)
            if len(values) != NUM_JOINTS:
                raise ValueError(f"trajectory {name} needs {NUM_JOINTS} values, got {len(values)}")
            if not np.all(np.isfinite(values)):
                raise ValueError(f"trajectory {name} must be finite, got {values}")
        if np.any(np.asarray(self.frequency) < 0) or np.any(np.asarray(self.amplitude) < 0):
            raise ValueError("trajectory amplitude and frequency must be >= 0")

    def peak_velocity(self) -> np.ndarray:
        return np.asarray(self.amplitude) * 2 * np.pi * np.asarray(self.frequency)

    def peak_acceleration(self) -> np.ndarray:
        return np.asarray(self.amplitude) * (2 * np.pi * np.asarray(self.frequency)) ** 2

    def check_limits(self, velocity_limit: np.ndarray, position_limit: np.ndarray) -> None:
        """Raise if the reference leaves the arm's position, velocity or acceleration limits."""
        reach = np.abs(np.asarray(self.offset)) + np.asarray(self.amplitude)
        for what, value, limit in (("position", reach, position_limit),
                                   ("velocity", self.peak_velocity(), velocity_limit),
                                   ("acceleration", self.peak_acceleration(), ACCELERATION_LIMIT)):
            bad = np.flatnonzero(value > limit)
            if bad.size:
                j = int(bad[0])
                raise ValueError(f"trajectory exceeds the {what} limit on joint {j}: {value[j]:.3f} > {limit[j]:.3f}")

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times t (s); arrays shaped (..., 6)."""
        t = np.asarray(t, dtype=float)[..., None]
        w = 2 * np.pi * np.asarray(self.frequency)
        arg = w * t + np.asarray(self.phase)
        a = np.asarray(self.amplitude)
        s, c = np.sin(arg), np.cos(arg)
        return np.asarray(self.offset) + a * s, a * w * c, -a * w * w * s

    def to_dict(self) -> dict:
        return asdict(self)
