"""The residual stage: the residual front end run over /joint_states as it fills.

`advance(states, upto)` feeds every stored sample up to `upto`, in stamp order, through the
ResidualFilter (fault_monitor/residuals.py, the function dataset windows use) and keeps its
outputs in ring buffers aligned with the streams. A missing sample (a gap, a rejected
value) ends a stretch: the filter restarts at the next present sample and its outputs
count only after the warm-up, so no residual is computed across a gap. Velocity absent
from the messages is the backward difference of position. For the seed paper's Eq. 12
inputs (no residuals) the stage does nothing.
"""

from __future__ import annotations

import numpy as np

from fault_monitor.model_input import InputSpec
from fault_monitor.pipeline.streams import StreamBuffer
from fault_monitor.residuals import RESIDUAL_FIELDS, SAMPLE_PERIOD_S, ResidualFilter
from fault_monitor.robot_model import RobotModel


class FeatureStage:
    def __init__(self, spec: InputSpec, robot: RobotModel | None, joints: int, capacity: int) -> None:
        self.active = spec.kind == "residual"
        if self.active and robot is None:
            raise ValueError("the residual input needs a robot model")
        self.spec = spec
        self.joints = joints
        self.capacity = capacity
        self.filter = ResidualFilter(robot, spec.residual) if self.active else None
        self.samples_processed = 0
        self.stretches = 0
        self.reset()

    def reset(self) -> None:
        c, j = self.capacity, self.joints
        self.values = {name: np.zeros((c, j)) for name in RESIDUAL_FIELDS} if self.active else {}
        self.index = np.full(c, -1, dtype=np.int64)          # sample index whose outputs are valid in a slot
        self.cursor = -1                                      # next sample index to process
        self._expected = -1                                   # sample that would continue the current stretch
        self._last_y: np.ndarray | None = None
        if self.filter is not None:
            self.filter.reset()

    def set_robot(self, robot: RobotModel) -> None:
        """Take a new robot description: residuals start afresh with it."""
        self.filter = ResidualFilter(robot, self.spec.residual)
        self.reset()

    def advance(self, states: StreamBuffer, upto: int) -> None:
        """Process every sample index in [cursor, upto] whose states are all present."""
        if not self.active or upto < 0:
            return
        start = self.cursor if self.cursor >= 0 else max(0, states.newest - self.capacity + 1)
        start = max(start, upto - self.capacity + 1)
        if upto < start:
            return
        index = np.arange(start, upto + 1)
        present = states.present(index).all(axis=1)
        self.index[index % self.capacity] = -1
        breaks = np.flatnonzero(np.diff(present.astype(np.int8)) != 0) + 1
        for run in np.split(np.arange(index.size), breaks):
            if run.size and present[run[0]]:
                self._process(states, index[run])
        self.cursor = upto + 1

    def _process(self, states: StreamBuffer, index: np.ndarray) -> None:
        if index[0] != self._expected:  # a new stretch
            self.filter.reset()
            self._last_y = None
            self.stretches += 1
        y = states.gather("position", index)
        yd = states.gather("velocity", index)
        if not np.isfinite(yd).all():
            previous = np.vstack([y[:1] if self._last_y is None else self._last_y[None, :], y[:-1]])
            yd = np.where(np.isfinite(yd), yd, (y - previous) / SAMPLE_PERIOD_S)
        block = self.filter.process(y, yd, states.gather("effort", index))
        slots = index % self.capacity
        for name in RESIDUAL_FIELDS:
            self.values[name][slots] = getattr(block, name)
        self.index[slots] = np.where(block.valid, index, -1)
        self._expected = int(index[-1]) + 1
        self._last_y = y[-1].copy()
        self.samples_processed += index.size

    def valid(self, index: np.ndarray) -> np.ndarray:
        """Residual outputs exist for these sample indices (any shape)."""
        if not self.active:
            return np.ones(np.shape(index), dtype=bool)
        return self.index[index % self.capacity] == index

    def gather(self, name: str, index: np.ndarray) -> np.ndarray:
        return self.values[name][index % self.capacity]
