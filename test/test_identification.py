"""Identifying the arm's dynamics from a healthy run: model error stops showing as sensor faults."""

import json
import subprocess

import numpy as np
import pytest

from conftest import executable
from model_fixtures import write_untrained_model

from fault_monitor.bag.samples import write_ros1
from fault_monitor.identification import Calibration, IdentificationConfig, calibrated, check_pairing, identify
from fault_monitor.model_io import read_input_spec
from fault_monitor.residuals import ResidualFilter
from fault_monitor.robot_model import RobotModelError, RobotParameters, build_robot_model
from sim_joint.messages import joint_state
from sim_joint.mismatch import ModelMismatch
from sim_joint.protocols import random_trajectory
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import ArmSimulator, SimConfig

PAYLOAD = 1.5


def run(mismatch, trajectory_seed, seconds, seed=3):
    config = SimConfig(trajectory=random_trajectory(np.random.default_rng(trajectory_seed)), payload_kg=PAYLOAD,
                       seed=seed, mismatch=ModelMismatch(mismatch, seed=7))
    s = ArmSimulator(config).run(int(seconds * 1000))
    return s["q_sensor"], s["v_sensor"], s["tau_meas"]


@pytest.fixture(scope="module")
def nominal():
    return build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=PAYLOAD))


def healthy_offset_z(robot, streams):
    b = ResidualFilter(robot).process(*streams)
    return np.abs((b.offset / b.offset_std)[2000:].mean(axis=0)), np.sqrt((b.r_m[2000:] ** 2).mean(axis=0))


@pytest.fixture(scope="module")
def ten_percent_segments():
    return [run(0.1, 100 + s, 8.0, seed=10 + s) for s in range(6)]


@pytest.fixture(scope="module")
def at_ten_percent(nominal, ten_percent_segments):
    return calibrated(nominal, identify(nominal, ten_percent_segments, source="test")), run(0.1, 999, 5.0)


def test_pairing_each_torque_with_the_period_it_drives_explains_the_simulator_better(nominal, ten_percent_segments):
    """The simulator's tau_meas at k is the torque applied from k on (residuals.py, torque_lead 1)."""
    as_read = identify(nominal, ten_percent_segments)
    paired = identify(nominal, ten_percent_segments, IdentificationConfig(torque_lead=1))
    assert (np.asarray(paired.rms_identified) < np.asarray(as_read.rms_identified)).all(), \
        (paired.rms_identified, as_read.rms_identified)


def test_a_mismatched_arm_looks_faulty_with_the_urdf_and_healthy_identified(nominal, at_ten_percent):
    identified, unseen = at_ten_percent       # a trajectory the identification never saw
    z_nominal, rms_nominal = healthy_offset_z(nominal, unseen)
    z_identified, rms_identified = healthy_offset_z(identified, unseen)
    assert z_nominal[1:5].max() > 30           # 10 % model error reads as a sensor offset of tens of sigma
    assert z_identified.max() < 6 and (rms_identified[:4] < 0.06).all()
    assert (rms_identified < rms_nominal).all() or rms_nominal.max() < 0.06


def test_identifying_a_perfect_model_changes_little(nominal):
    segments = [run(0.0, 200 + s, 8.0, seed=20 + s) for s in range(6)]
    identified = calibrated(nominal, identify(nominal, segments))
    unseen = run(0.0, 998, 5.0)
    _, rms_nominal = healthy_offset_z(nominal, unseen)
    z, rms = healthy_offset_z(identified, unseen)
    assert (rms <= 1.2 * rms_nominal + 1e-3).all() and z.max() < 6


def test_a_calibration_survives_its_file(tmp_path, nominal):
    calibration = identify(nominal, [run(0.05, 300, 6.0)], source="file test")
    calibration.save(tmp_path / "c.json")
    again = Calibration.load(tmp_path / "c.json")
    assert np.array_equal(again.inertial, calibration.inertial) and again.joints == tuple(JOINT_NAMES)


def test_a_calibrations_pairing_travels_in_its_file_and_older_files_read_as_zero(tmp_path, nominal):
    calibration = identify(nominal, [run(0.05, 300, 6.0)], IdentificationConfig(torque_lead=1))
    calibration.save(tmp_path / "c.json")
    assert Calibration.load(tmp_path / "c.json").torque_lead == 1
    older = json.loads((tmp_path / "c.json").read_text())
    del older["torque_lead"]                          # written before the option
    (tmp_path / "c.json").write_text(json.dumps(older))
    assert Calibration.load(tmp_path / "c.json").torque_lead == 0
    for bad in (2, "1", True):
        (tmp_path / "c.json").write_text(json.dumps(older | {"torque_lead": bad}))
        with pytest.raises(RobotModelError, match="calibration torque_lead must be one of"):
            Calibration.load(tmp_path / "c.json")


@pytest.mark.parametrize("text, message", [
    ("{not json", "cannot read the calibration"),
    ('{"format": "other"}', "not a fault_monitor calibration"),
    ('{"format": "fault_monitor.calibration/1", "joints": ["a"], "inertial": [1], "friction": [1], '
     '"armature": [1], "samples": 1}', "10 per body"),
])
def test_bad_calibration_files_are_refused(tmp_path, text, message):
    (tmp_path / "c.json").write_text(text)
    with pytest.raises(RobotModelError, match=message):
        Calibration.load(tmp_path / "c.json")


def test_a_calibration_for_other_joints_is_refused(nominal):
    calibration = identify(nominal, [run(0.0, 301, 6.0)])
    calibration.joints = ("a", "b", "c", "d", "e", "f")
    with pytest.raises(RobotModelError, match="made for joints"):
        calibrated(nominal, calibration)


def test_the_dynamics_say_whether_they_were_identified(nominal):
    """What /diagnostics says of the residuals' dynamics: the URDF's (and why that is risky) or a calibration's."""
    assert nominal.identified == "" and nominal.calibration_note.startswith("none: the URDF's dynamics")
    robot = calibrated(nominal, identify(nominal, [run(0.0, 301, 6.0)], source="arm.json"))
    assert robot.identified == "arm.json" and robot.calibration_note == "identified (arm.json)"


def test_calibrate_reads_a_bag_and_the_monitor_takes_the_result(tmp_path, ros_env):
    y, yd, tau = run(0.1, 400, 6.0)
    t0 = 1_700_000_000 * 10 ** 9
    stamps = [t0 + k * 10 ** 6 for k in range(len(y))]
    messages = [("/joint_states", joint_state(list(JOINT_NAMES), stamp, y[k], yd[k], tau[k]), stamp)
                for k, stamp in enumerate(stamps)]
    bag = write_ros1(tmp_path / "healthy.bag", messages)   # any format replay reads
    out = tmp_path / "arm.json"
    model = write_untrained_model(tmp_path / "m.pt")   # its residuals pair as read (torque_lead 0)
    result = subprocess.run([executable("calibrate"), str(bag), "-o", str(out), "--payload", str(PAYLOAD),
                             "--model", str(model)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "with --torque-lead 0;" in result.stdout and json.loads(out.read_text())["torque_lead"] == 0
    assert "upperArm_joint" in result.stdout and json.loads(out.read_text())["samples"] == len(y)
    # the simulator's effort leads its state by a sample (residuals.py): the other pairing fits it better
    other = result.stdout.split("identified residual rms with --torque-lead 1:")[1].split("N m")[0]
    as_read = json.loads(out.read_text())["rms_identified"]
    assert sum(map(float, other.split())) < 0.95 * sum(as_read), (other, as_read)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    refused = subprocess.run([executable("monitor"), "--ros-args", "-p", f"model_path:={model}", "-p",
                              f"calibration:={bad}"], env=ros_env, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "not a fault_monitor calibration" in refused.stderr
    assert "Traceback" not in refused.stderr
    paired_otherwise = tmp_path / "lead1.json"
    paired_otherwise.write_text(json.dumps(json.loads(out.read_text()) | {"torque_lead": 1}))
    refused = subprocess.run([executable("monitor"), "--ros-args", "-p", f"model_path:={model}", "-p",
                              f"calibration:={paired_otherwise}"], env=ros_env, capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 2 and "identified with torque_lead 1, the model pairs torque and state with " \
        "torque_lead 0" in refused.stderr, refused.stderr
    assert "Traceback" not in refused.stderr


def test_calibrate_pairs_as_the_shipped_model_unless_told(tmp_path, capsys):
    """A calibration made with calibrate's defaults is one the monitor's default model accepts."""
    from fault_monitor.calibrate import main
    y, yd, tau = run(0.1, 401, 2.0)
    stamps = [10 ** 9 + k * 10 ** 6 for k in range(len(y))]
    messages = [("/joint_states", joint_state(list(JOINT_NAMES), s, y[k], yd[k], tau[k]), s)
                for k, s in enumerate(stamps)]
    bag = write_ros1(tmp_path / "healthy.bag", messages)
    shipped = read_input_spec().residual
    assert main([str(bag), "-o", str(tmp_path / "default.json"), "--payload", str(PAYLOAD)]) == 0
    check_pairing(Calibration.load(tmp_path / "default.json"), shipped)       # accepted: no RobotModelError
    assert main([str(bag), "-o", str(tmp_path / "told.json"), "--payload", str(PAYLOAD),
                 "--torque-lead", str(1 - shipped.torque_lead)]) == 0
    assert Calibration.load(tmp_path / "told.json").torque_lead == 1 - shipped.torque_lead
    capsys.readouterr()
    (tmp_path / "bad.pt").write_bytes(b"")
    assert main([str(bag), "-o", str(tmp_path / "x.json"), "--model", str(tmp_path / "bad.pt")]) == 2
    err = capsys.readouterr().err
    assert "bad.json: metadata file not found" in err and "Traceback" not in err, err


def test_calibrate_says_what_is_missing(tmp_path):
    stamps = [10 ** 9 + k * 10 ** 6 for k in range(50)]
    bag = write_ros1(tmp_path / "short.bag", [
        ("/joint_states", joint_state(list(JOINT_NAMES), stamp, np.zeros(6), np.zeros(6), np.zeros(6)), stamp)
        for stamp in stamps])
    result = subprocess.run([executable("calibrate"), str(bag), "-o", str(tmp_path / "x.json")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "no stretch of 1000 consecutive" in result.stderr


def test_calibrate_refuses_an_output_it_cannot_write_before_identifying(tmp_path, capsys):
    """-o below a file was a traceback, and only after the whole identification."""
    from fault_monitor.calibrate import main
    (tmp_path / "a_file").write_text("")
    assert main([str(tmp_path / "not_read.bag"), "-o", str(tmp_path / "a_file" / "arm.json")]) == 2
    err = capsys.readouterr().err
    assert "--output" in err and "a_file is a file, not a directory" in err, err
    assert "not_read.bag" not in err   # refused before the bag was opened
    (tmp_path / "a_dir").mkdir()
    assert main([str(tmp_path / "not_read.bag"), "-o", str(tmp_path / "a_dir")]) == 2
    err = capsys.readouterr().err
    assert "--output" in err and "is a directory" in err and "not_read.bag" not in err, err
