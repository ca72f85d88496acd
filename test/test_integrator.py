"""The 1 ms RK4 plant step against the 0.1 ms Euler reference.

Closed-loop state error, and the per-class statistics of generate_dataset's residual-like signals.
"""

import numpy as np
import pytest

from fault_monitor.dataset import Dataset
from fault_monitor.labels import CODES
from sim_joint.faults import nominal_fault
from sim_joint.generate_dataset import generate
from sim_joint.simulator import ArmSimulator, ScheduledFault, SimConfig

# name -> schedule. F3 freezes the encoder: the joint runs away with no position feedback, so
# an integration error is never corrected. F7 on upperArm_joint lets the arm fall into its
# stop (the 0.1 ms stop steps).
CASES = {
    "healthy": [],
    "F6 on wrist1": [ScheduledFault(1.0, 3, nominal_fault("F6", 30.0))],
    "F1 on foreArm": [ScheduledFault(1.0, 2, nominal_fault("F1", 100.0))],
    "F3 on shoulder, open loop": [ScheduledFault(0.5, 0, nominal_fault("F3", 100.0))],
    "F7 on upperArm, into the stop": [ScheduledFault(1.0, 1, nominal_fault("F7", 100.0))],
}
SECONDS = 4.0
# The two integrators share the noise sequence; they differ by the reference's own
# discretisation error: measured 5e-6 rad (healthy) to 2.3e-4 rad (a joint into its stop)
# here, and 4.7e-4 rad at most over bench_sim's ten 8 s episodes (F3's open-loop runaway,
# 4.5 s long). 1e-3 rad (0.06 deg) is 17 times below the smallest sensor offset fault (1 deg).
STATE_TOLERANCE_RAD = 1e-3
# Away from the stops the velocities agree to 2e-3 rad/s (measured); at a stop the impact
# moment shifts by a fraction of a 0.1 ms step and the bounce differs transiently.
VELOCITY_TOLERANCE_RAD_S = 5e-3


def _run(schedule, integrator):
    cfg = SimConfig(seed=4, payload_kg=1.0, integrator=integrator)
    return ArmSimulator(cfg, schedule=schedule).run(int(SECONDS * 1000))


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_rk4_step_agrees_with_the_reference_and_is_closer_to_the_converged_solution(case):
    schedule = CASES[case]
    rk4, reference, converged = (_run(schedule, name) for name in ("rk4_1ms", "euler_0.1ms", "rk4_0.1ms"))
    assert np.abs(rk4["q_true"] - reference["q_true"]).max() <= STATE_TOLERANCE_RAD
    if np.abs(reference["q_true"]).max() < 3.05 - 0.1:  # never near a stop
        assert np.abs(rk4["v_sensor"] - reference["v_sensor"]).max() <= VELOCITY_TOLERANCE_RAD_S
    # Against ten RK4 steps per sample (converged: halving again changes nothing measurable),
    # the 1 ms step's error is a thousandth of the reference's or less (measured: 1e-11 rad
    # against 5e-6 .. 2e-4 rad).
    error_rk4 = np.abs(rk4["q_true"] - converged["q_true"]).max()
    error_reference = np.abs(reference["q_true"] - converged["q_true"]).max()
    assert error_rk4 <= 1e-3 * error_reference
    np.testing.assert_array_equal(rk4["label"], reference["label"])


RESIDUALS = {
    "tracking error y - q_ref": lambda a: a["q_sensor"] - a["q_ref"],
    "measured torque": lambda a: a["tau_meas"],
    "tau_meas - tau_cmd": lambda a: a["tau_meas"] - a["tau_cmd"],
    "q_true - q_sensor": lambda a: a["q_true"] - a["q_sensor"],
}
# Each statistic (mean, std, 5th/50th/95th percentile) of each signal, per class, pooled over
# every episode and joint, may move by this fraction of the class's spread (std). Measured on
# this dataset: at most 0.03 (q_true - q_sensor of a healthy-sensor class, whose spread is
# below one encoder count, so a percentile moves by whole counts), 0.003 elsewhere; the same
# episodes with another noise seed (same integrator) move the statistics by up to 0.11.
STATISTIC_TOLERANCE = 0.05


def _class_statistics(root) -> dict[tuple[str, int], np.ndarray]:
    pooled: dict[tuple[str, int], list[np.ndarray]] = {}
    for _, arrays in Dataset(root).episodes():
        label = arrays["label"]
        for name, signal in RESIDUALS.items():
            values = signal(arrays)
            for class_id in np.unique(label):
                pooled.setdefault((name, int(class_id)), []).append(values[label == class_id])
    out = {}
    for key, parts in pooled.items():
        x = np.concatenate(parts).astype(np.float64)
        out[key] = np.array([x.mean(), x.std(), *np.percentile(x, [5, 50, 95])])
    return out


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrators")
    for integrator in ("rk4_1ms", "euler_0.1ms"):
        generate("generalization", root / integrator, seed=3, num_episodes=20, progress=False, integrator=integrator,
                 calibration=False)   # the integrators are compared, not the identification
    return root


def test_generate_dataset_keeps_its_per_class_residual_statistics(datasets):
    new = _class_statistics(datasets / "rk4_1ms")
    reference = _class_statistics(datasets / "euler_0.1ms")
    assert set(new) == set(reference) and {k[1] for k in new} == set(range(1, len(CODES) + 1))
    for key, ref in reference.items():
        spread = ref[1]
        moved = np.abs(new[key] - ref) / spread
        assert moved.max() <= STATISTIC_TOLERANCE, (key, moved)
    for name in ("rk4_1ms", "euler_0.1ms"):
        assert Dataset(datasets / name).header["integrator"] == name
