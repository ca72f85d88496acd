"""The arm's rigid-body dynamics over one 1 ms sample, with the drive torque held.

Within a sample the delivered torque tau is constant and the viscous friction is evaluated
once, at the sample's start (b_v v_k: over 1 ms it changes by under 2 % of itself), so away
from the position stops the plant is the smooth ODE

    q' = v,   v' = ABA(q, v, tau - b_v v_k),

whose input changes only at sample boundaries. Integrators (SimConfig.integrator):

  rk4_1ms      one classic fourth-order Runge-Kutta step of 1 ms: four ABA calls a sample.
               The default. Its state error against a converged solution (rk4_0.1ms) is
               below the reference's own (test/test_integrator.py, bench/bench_sim.py).
  euler_0.1ms  ten 0.1 ms semi-implicit Euler steps: ten ABA calls. The simulator's only
               integrator before rk4_1ms; kept as the reference it is checked against.
  rk4_0.1ms    ten 0.1 ms RK4 steps (forty ABA calls): a converged solution, for checks.

Near the stops (a joint within STOP_MARGIN of its position limit) every integrator takes the
reference's ten 0.1 ms semi-implicit Euler steps with friction and the stop force evaluated at
each step: the stop is a 200 Hz spring-damper that a 1 ms step would not resolve. A joint
moves at most 1.5 mrad in a sample, so a step that starts outside the margin never reaches
the stop, which is felt only past the limit.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from sim_joint.robot import Robot

SAMPLE_PERIOD_S = 1e-3
STOP_SUBSTEPS = 10                 # 0.1 ms steps near the stops (and for euler_0.1ms)
STOP_MARGIN = 0.1                  # rad inside the position limit where the stop steps begin
STOP_FREQUENCY_HZ = 200.0
STOP_DAMPING_RATIO = 0.7
# name -> (method, steps per 1 ms sample)
INTEGRATORS = {"rk4_1ms": ("rk4", 1), "euler_0.1ms": ("euler", 10), "rk4_0.1ms": ("rk4", 10)}
DEFAULT_INTEGRATOR = "rk4_1ms"


def check_integrator(name: str) -> None:
    if name not in INTEGRATORS:
        raise ValueError(f"unknown integrator {name!r}; expected one of {', '.join(INTEGRATORS)}")


class PlantDynamics:
    """Advances the plant's (q, v) in place over one sample under a held torque."""

    def __init__(self, robot: Robot, q0: np.ndarray, integrator: str = DEFAULT_INTEGRATOR) -> None:
        check_integrator(integrator)
        self.method, self.steps = INTEGRATORS[integrator]
        self.model = robot.model
        self.data = robot.model.createData()
        self.friction = robot.friction
        self.q_limit = robot.position_limit
        self.stop_band = robot.position_limit - STOP_MARGIN
        # Stop stiffness and damping scaled by each joint's inertia: a 200 Hz, well-damped stop.
        inertia = np.diag(pin.crba(self.model, self.model.createData(), q0)).copy()
        w = 2 * np.pi * STOP_FREQUENCY_HZ
        self.stop_k = inertia * w * w
        self.stop_c = inertia * 2 * STOP_DAMPING_RATIO * w

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        """(q, v) at the next sample, the delivered torque tau held over this one."""
        if (np.abs(q) > self.stop_band).any():
            self._euler_with_stops(q, v, tau)
        elif self.method == "rk4":
            self._rk4(q, v, tau - self.friction * v)
        else:
            self._euler(q, v, tau - self.friction * v)

    def _euler(self, q: np.ndarray, v: np.ndarray, tau_net: np.ndarray) -> None:
        model, data, aba = self.model, self.data, pin.aba
        h = SAMPLE_PERIOD_S / self.steps
        for _ in range(self.steps):
            v += aba(model, data, q, v, tau_net) * h
            q += v * h

    def _rk4(self, q: np.ndarray, v: np.ndarray, tau_net: np.ndarray) -> None:
        model, data, aba = self.model, self.data, pin.aba
        h = SAMPLE_PERIOD_S / self.steps
        half, sixth = 0.5 * h, h / 6.0
        for _ in range(self.steps):
            a1 = aba(model, data, q, v, tau_net)
            v2 = v + half * a1
            a2 = aba(model, data, q + half * v, v2, tau_net)
            v3 = v + half * a2
            a3 = aba(model, data, q + half * v2, v3, tau_net)
            v4 = v + h * a3
            a4 = aba(model, data, q + h * v3, v4, tau_net)
            v2 += v3
            v2 *= 2.0
            v2 += v
            v2 += v4
            q += sixth * v2
            a2 += a3
            a2 *= 2.0
            a2 += a1
            a2 += a4
            v += sixth * a2

    def _euler_with_stops(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        model, data, aba = self.model, self.data, pin.aba
        h = SAMPLE_PERIOD_S / STOP_SUBSTEPS
        for _ in range(STOP_SUBSTEPS):
            over = np.abs(q) - self.q_limit
            stop = np.where(over > 0, -self.stop_k * np.sign(q) * over - self.stop_c * v, 0.0)
            v += aba(model, data, q, v, tau - self.friction * v + stop) * h
            q += v * h
