"""Closed-loop simulation of the arm: Pinocchio forward dynamics, 1 kHz control.

Per 1 ms sample k (time t_k = k ms):
  1. sensors read the true state (FaultState.sensor_output):  y = lambda (q + n_q) + f_b,
     quantised to the encoder resolution; velocity lambda (v + n_v) (the derivative of the
     same faulty sensor);
  2. the computed-torque controller, with its model of the arm (the nominal model and the
     payload it is told, as set on a real controller), sees only the sensors:
        tau_cmd = RNEA(y, yd, qdd_ref + Kp (q_ref - y) + Kd (qd_ref - yd)) + b_v yd,
     saturated at the torque limit; the drive then limits speed as servo drives do, from
     its own motor encoder (healthy even when the link sensor fails): beyond the joint's
     velocity limit it brakes, tau_cmd -= D (v - clip(v, -v_max, v_max)). A frozen
     encoder (F3) therefore drives its joint to the stop at the speed limit, not at
     whatever speed saturated torque reaches;
  3. the actuator delivers tau = sat(rho tau_cmd + f_a) (FaultState.actuator_output), held
     for the next 1 ms; the joint torque sensor measures tau + n_tau;
  4. the plant integrates  qdd = ABA(q, v, tau - b_v v_k + tau_stop)  over the sample
     (sim_joint/integrator.py: one 1 ms RK4 step by default, 0.1 ms steps near the stops;
     viscous friction b_v v evaluated once per sample, at its start).
The sample published for t_k is (y, yd, tau_meas) with the command (q_ref, qd_ref, tau_cmd).
tau_stop is a stiff spring-damper at the position limits, felt only past them (a frozen
sensor or a limp joint can drive a joint into its stop).

The plant is the controller's model unless SimConfig.mismatch makes it differ
(sim_joint/mismatch.py): then the arm that moves has its own masses, centres of mass,
inertias, friction, rotor inertia and payload, while the controller keeps the nominal ones.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import pinocchio as pin

from fault_monitor.labels import FaultLabel
from sim_joint.faults import FaultState, JointFault
from sim_joint.integrator import DEFAULT_INTEGRATOR, SAMPLE_PERIOD_S, PlantDynamics, check_integrator
from sim_joint.mismatch import ModelMismatch, plant_robot
from sim_joint.robot import NUM_JOINTS, load_robot
from sim_joint.trajectory import SineTrajectory

ENCODER_BITS = 19                  # single-turn absolute encoder
CHUNK = 10_000                     # samples whose reference and noise are prepared at once


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement noise; `scale` multiplies every standard deviation.

    Defaults: a 19-bit encoder with 10 urad of noise, 1 mrad/s on the velocity estimate, and joint torque
    sensors with 0.05 N m (large joints) and 0.02 N m (wrists) standard deviation.
    """

    position_std: float = 1e-5
    velocity_std: float = 1e-3
    torque_std: tuple[float, ...] = (0.05, 0.05, 0.05, 0.02, 0.02, 0.02)
    encoder_bits: int = ENCODER_BITS
    scale: float = 1.0

    @property
    def resolution(self) -> float:
        return 2 * np.pi / 2 ** self.encoder_bits


@dataclass(frozen=True)
class ControllerConfig:
    """Computed-torque gains from a critically damped closed-loop bandwidth (same on every joint)."""

    bandwidth_hz: float = 6.0
    damping_ratio: float = 1.0

    @property
    def kp(self) -> float:
        return (2 * np.pi * self.bandwidth_hz) ** 2

    @property
    def kd(self) -> float:
        return 2 * self.damping_ratio * 2 * np.pi * self.bandwidth_hz


@dataclass(frozen=True)
class SimConfig:
    """One simulated arm.

    payload_kg is what the controller is told (the plant carries it too unless `mismatch` makes the plant
    differ from the controller's model).
    """

    trajectory: SineTrajectory = field(default_factory=SineTrajectory)
    payload_kg: float = 0.0
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    seed: int = 0
    mismatch: ModelMismatch = field(default_factory=ModelMismatch)
    integrator: str = DEFAULT_INTEGRATOR  # sim_joint/integrator.py

    def __post_init__(self) -> None:
        check_integrator(self.integrator)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ScheduledFault:
    """At time_s, joint gets `fault` (HEALTHY_JOINT clears it)."""

    time_s: float
    joint: int
    fault: JointFault


STREAMS = ("q_ref", "qd_ref", "q_sensor", "v_sensor", "tau_meas", "tau_cmd", "q_true")


class Streams:
    """Preallocated per-sample arrays (n, 6) of every stream plus the per-joint label."""

    def __init__(self, n: int) -> None:
        self.arrays = {name: np.empty((n, NUM_JOINTS), dtype=np.float64) for name in STREAMS}
        self.label = np.empty((n, NUM_JOINTS), dtype=np.int8)   # class_id 1..10
        self.n = n

    def __getitem__(self, name: str) -> np.ndarray:
        return self.label if name == "label" else self.arrays[name]


class ArmSimulator:
    """The simulated arm in closed loop. Offline and live use the same `advance` loop."""

    def __init__(self, config: SimConfig = SimConfig(), schedule: list[ScheduledFault] | None = None) -> None:
        self.config = config
        # The controller's model: the nominal arm with the payload it is told. The plant (the
        # arm that moves) is the same model unless config.mismatch perturbs it.
        self.robot_for_control = load_robot(config.payload_kg)
        self.robot = plant_robot(config.mismatch, config.payload_kg) if config.mismatch.active \
            else self.robot_for_control
        config.trajectory.check_limits(self.robot.velocity_limit, self.robot.position_limit)
        self._ctrl_data = self.robot_for_control.model.createData()
        self._rng = np.random.default_rng(config.seed)
        self.faults = FaultState(NUM_JOINTS)
        self._schedule = sorted(schedule or [], key=lambda e: e.time_s)
        self._next_event = 0
        self.k = 0
        q0, v0, _ = config.trajectory.sample(0.0)
        self.q = np.array(q0, dtype=float)
        self.v = np.array(v0, dtype=float)
        self._last_y = self.q.copy()
        self._plant = PlantDynamics(self.robot, self.q, config.integrator)
        self._kp = config.controller.kp
        self._kd = config.controller.kd
        noise = config.noise
        self._noise_std = np.stack([np.full(NUM_JOINTS, noise.position_std), np.full(NUM_JOINTS, noise.velocity_std),
                                    np.asarray(noise.torque_std, dtype=float)]) * noise.scale
        self._resolution = noise.resolution
        self._tau_limit = self.robot_for_control.torque_limit
        # Drive speed limiter (the drive's own tuning, from the nominal inertia): removes half of
        # a velocity excess per 1 ms sample.
        cmodel = self.robot_for_control.model
        inertia = np.diag(pin.crba(cmodel, cmodel.createData(), self.q)).copy()
        self._brake = 0.5 * inertia / SAMPLE_PERIOD_S

    @property
    def time_s(self) -> float:
        """Time of the next sample to be produced."""
        return self.k * SAMPLE_PERIOD_S

    @property
    def labels(self) -> list[FaultLabel]:
        return list(self.faults.labels)

    def inject(self, joint: int, fault: JointFault) -> None:
        """Apply `fault` on `joint` from the next sample on (HEALTHY_JOINT clears)."""
        self.faults.set(joint, fault, last_reading=float(self._last_y[joint]))

    def _apply_due_events(self, t: float) -> None:
        while self._next_event < len(self._schedule) and self._schedule[self._next_event].time_s <= t + 1e-12:
            event = self._schedule[self._next_event]
            self.inject(event.joint, event.fault)
            self._next_event += 1

    def advance(self, out: Streams, start: int = 0, count: int | None = None) -> None:
        """Produce `count` samples into out[start:start+count] (chunking does not change them)."""
        count = out.n - start if count is None else count
        for chunk_start in range(start, start + count, CHUNK):
            self._advance_chunk(out, chunk_start, min(CHUNK, start + count - chunk_start))

    def _advance_chunk(self, out: Streams, start: int, count: int) -> None:
        end = start + count
        arrays = out.arrays
        # Reference and noise for the whole chunk in a few vectorised calls; the noise is
        # drawn in sample order, so any chunking gives the same stream for a seed.
        t = (self.k + np.arange(count)) * SAMPLE_PERIOD_S
        q_ref, qd_ref, qdd_ref = self.config.trajectory.sample(t)
        arrays["q_ref"][start:end] = q_ref
        arrays["qd_ref"][start:end] = qd_ref
        ff_acc = qdd_ref + self._kp * q_ref + self._kd * qd_ref  # reference part of the PD law
        noise = self._rng.standard_normal((count, 3, NUM_JOINTS)) * self._noise_std
        noise_q, noise_v = noise[:, 0], noise[:, 1]

        cmodel, cdata, rnea = self.robot_for_control.model, self._ctrl_data, pin.rnea
        faults, plant_step = self.faults, self._plant.step
        kp, kd, res = self._kp, self._kd, self._resolution
        tau_limit, neg_limit = self._tau_limit, -self._tau_limit
        v_limit, neg_v_limit = self.robot.velocity_limit, -self.robot.velocity_limit
        friction = self.robot_for_control.friction  # the controller compensates the nominal friction
        y_o, yd_o, tm_o, tc_o = arrays["q_sensor"], arrays["v_sensor"], arrays["tau_meas"], arrays["tau_cmd"]
        qt_o, lab_o = arrays["q_true"], out.label
        q, v = self.q, self.v
        schedule = self._schedule
        for c in range(count):
            i = start + c
            if self._next_event < len(schedule):
                self._apply_due_events(self.k * SAMPLE_PERIOD_S)
            # 1. sensors
            y = faults.sensor_output(q, noise_q[c], res)
            yd = faults.sensor_velocity(v, noise_v[c])
            # 2. controller
            tau_cmd = rnea(cmodel, cdata, y, yd, ff_acc[c] - (kp * y + kd * yd)) + friction * yd
            if (np.abs(v) > v_limit).any():
                tau_cmd -= self._brake * (v - np.minimum(np.maximum(v, neg_v_limit), v_limit))
            np.minimum(np.maximum(tau_cmd, neg_limit, out=tau_cmd), tau_limit, out=tau_cmd)
            # 3. actuator
            tau = faults.actuator_output(tau_cmd, tau_limit)
            qt_o[i] = q
            y_o[i] = y
            yd_o[i] = yd
            tm_o[i] = tau
            tc_o[i] = tau_cmd
            lab_o[i] = faults.class_ids
            # 4. dynamics: (q, v) in place to the next sample
            plant_step(q, v, tau)
            self._last_y = y
            self.k += 1
        tm_o[start:end] += noise[:, 2]  # the torque sensor's noise

    def run(self, n: int) -> Streams:
        """Simulate n samples (n ms) and return every stream."""
        out = Streams(n)
        self.advance(out)
        return out
