"""A commissioning run: the episode's own plant, healthy, on other trajectories, for identification.

Before a monitor is trusted with an arm, its dynamics are identified from a healthy run
(fault_monitor/identification.py). For a simulated episode that run is CALIBRATION_SEGMENTS
segments of CALIBRATION_SEGMENT_S seconds on the same plant (the same mismatch seed and
payload, the same noise level), each on its own random trajectory (protocols.random_trajectory,
so the run covers the working range the episodes use) and with its own noise seed, no fault.
The identified parameters are what the monitor would use for that arm; they are stored
with the episode (dataset key `calibration`, fault_monitor/identification.py's layout).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fault_monitor.identification import Calibration, IdentificationConfig, identify
from fault_monitor.robot_model import RobotParameters, build_robot_model
from sim_joint.protocols import EpisodeSpec, random_trajectory
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator

CALIBRATION_SEGMENTS = 6
CALIBRATION_SEGMENT_S = 8.0
_TAG = 0x63616C69  # keeps the calibration's random draws apart from the episode's


def calibration_segments(spec: EpisodeSpec, integrator: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(y, yd, tau) of each healthy segment on the episode's plant."""
    rng = np.random.default_rng([int(spec.seed), _TAG])
    base = replace(spec.sim_config(), integrator=integrator)
    out = []
    for _ in range(CALIBRATION_SEGMENTS):
        config = replace(base, trajectory=random_trajectory(rng), seed=int(rng.integers(1 << 31)))
        streams = ArmSimulator(config).run(int(CALIBRATION_SEGMENT_S * 1000))
        out.append((streams["q_sensor"], streams["v_sensor"], streams["tau_meas"]))
    return out


def calibrate_episode(spec: EpisodeSpec, integrator: str, torque_lead: int = 0) -> Calibration:
    """Identify the dynamics of the episode's plant, as the monitor would know them."""
    nominal = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=spec.payload_kg))
    return identify(nominal, calibration_segments(spec, integrator), IdentificationConfig(torque_lead=torque_lead),
                    source=f"episode {spec.episode_id}")


def calibration_array(calibration: Calibration) -> np.ndarray:
    """Flatten a calibration into the dataset's layout: inertial parameters, friction, armature."""
    return np.concatenate([calibration.inertial, calibration.friction, calibration.armature])
