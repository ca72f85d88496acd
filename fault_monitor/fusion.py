"""Eq. 12 of the seed paper: Fault = a * dSensor + b * Actuator, per joint.

dSensor  = sensor output - reference position (rad)
Actuator = measured actuator torque (N m)
This is THE function that turns raw streams into classifier input: dataset windows,
the online monitor and replay all call `fuse`, so training and inference cannot differ.

Two input variants share it: `fused` (the paper's scalar, one channel) and
`two_channel` (a * dSensor and b * Actuator kept apart).

Default coefficients (per joint, shoulder..wrist3): b = 1 / torque limit, so the torque
term is a fraction of the joint's range (|b tau| <= 1); a = 1 / (1 degree), so an error
of one degree weighs as much as the full torque range. Faults move dSensor by 0.01-2
degrees and the torque by 1-10 % of the range, which puts the two terms on a comparable
scale (README "Fusion" shows the measured spread).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

MODES = ("fused", "two_channel")
TORQUE_LIMIT = (100.0, 100.0, 100.0, 30.0, 30.0, 30.0)  # models/aubo_i3.urdf effort limits


@dataclass(frozen=True)
class Fusion:
    """Coefficients and variant of Eq. 12."""

    a: tuple[float, ...] = tuple(1.0 / math.radians(1.0) for _ in TORQUE_LIMIT)  # 1/rad
    b: tuple[float, ...] = tuple(1.0 / t for t in TORQUE_LIMIT)                  # 1/(N m)
    mode: str = "fused"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"fusion mode {self.mode!r}; expected one of {MODES}")
        if len(self.a) != len(self.b):
            raise ValueError(f"fusion needs as many a as b coefficients ({len(self.a)} vs {len(self.b)})")
        if not all(math.isfinite(x) for x in self.a + self.b):
            raise ValueError("fusion coefficients must be finite")

    @property
    def channels(self) -> int:
        return 1 if self.mode == "fused" else 2

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Fusion":
        return cls(a=tuple(float(x) for x in d["a"]), b=tuple(float(x) for x in d["b"]), mode=str(d["mode"]))

    def select(self, joints: list[int] | tuple[int, ...]) -> "Fusion":
        """Coefficients for a subset of joints, in that order."""
        return Fusion(tuple(self.a[j] for j in joints), tuple(self.b[j] for j in joints), self.mode)


def fuse(sensor: np.ndarray, reference: np.ndarray, torque: np.ndarray, fusion: Fusion,
         out: np.ndarray | None = None) -> np.ndarray:
    """Classifier input from raw streams.

    sensor, reference, torque: arrays (..., J, T), joint axis second to last, with J equal
    to the number of coefficients. Returns float32 (..., J, C, T), C = fusion.channels.
    """
    a = np.asarray(fusion.a, dtype=np.float64)[:, None]
    b = np.asarray(fusion.b, dtype=np.float64)[:, None]
    if sensor.shape[-2] != a.shape[0]:
        raise ValueError(f"fuse: {sensor.shape[-2]} joints in the data, {a.shape[0]} in the coefficients")
    position_term = a * (np.asarray(sensor, dtype=np.float64) - reference)
    torque_term = b * np.asarray(torque, dtype=np.float64)
    shape = sensor.shape[:-1] + (fusion.channels, sensor.shape[-1])
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    if fusion.mode == "fused":
        out[..., 0, :] = position_term + torque_term
    else:
        out[..., 0, :] = position_term
        out[..., 1, :] = torque_term
    return out
