"""models/aubo_i3.urdf against the reference parameters (shared/reference/aubo_i3.md)."""

import numpy as np
import pinocchio as pin
import pytest

from sim_joint.robot import ACCELERATION_LIMIT, HOME, JOINT_NAMES, VISCOUS_FRICTION, gravity_torque, load_robot

# Reference figure: Pinocchio generalized gravity at the home pose, no payload.
REFERENCE_GRAVITY = np.array([0.0, 8.47, -5.68, -0.42, 0.0, 0.0])


def test_urdf_has_the_six_joints_in_order_with_documented_limits():
    robot = load_robot()
    assert robot.joint_names == JOINT_NAMES
    assert robot.model.nq == 6
    np.testing.assert_allclose(robot.position_limit, 3.05)
    np.testing.assert_allclose(robot.velocity_limit, [1.5, 1.5, 1.5, 1.3, 1.3, 1.3])
    np.testing.assert_allclose(robot.torque_limit, [100, 100, 100, 30, 30, 30])
    np.testing.assert_allclose(ACCELERATION_LIMIT, [30, 30, 30, 25, 25, 25])


def test_gravity_torque_at_home_reproduces_the_reference_figure():
    # "about [0, 8.47, -5.68, -0.42, 0, 0]": this URDF gives [0, 8.467, -5.654, -0.411, 0, 0],
    # within 0.03 N m (0.5 % of the largest) of the rounded reference.
    g = gravity_torque(load_robot(armature=False), HOME)
    np.testing.assert_allclose(g, REFERENCE_GRAVITY, atol=0.03)


def test_total_mass_matches_the_link_table():
    robot = load_robot()
    masses = [robot.model.inertias[i].mass for i in range(1, robot.model.njoints)]
    assert sum(masses) == pytest.approx(1.173 + 2.7791 + 1.5214 + 0.63348 * 2 + 0.13713, rel=1e-6)


def test_payload_adds_gravity_load_on_the_shoulder_lift_joint():
    g0 = gravity_torque(load_robot(0.0), HOME)
    g3 = gravity_torque(load_robot(3.0), HOME)
    assert g3[1] > g0[1] + 5.0  # 3 kg at ~0.26 m from the upperArm axis
    assert g3[0] == pytest.approx(0.0, abs=1e-9)  # the shoulder axis is vertical


def test_payload_outside_the_rated_range_is_refused():
    with pytest.raises(ValueError, match="payload"):
        load_robot(3.5)


def test_armature_is_used_by_the_dynamics():
    robot = load_robot()
    data = robot.model.createData()
    m = pin.crba(robot.model, data, HOME)
    assert np.all(np.diag(m) >= robot.model.armature)


def test_friction_is_a_property_of_each_robot():
    a, b = load_robot(), load_robot()
    np.testing.assert_array_equal(a.friction, VISCOUS_FRICTION)
    a.friction[0] = 99.0  # a perturbed plant has its own; the nominal value is not shared state
    assert b.friction[0] == VISCOUS_FRICTION[0] == 8.0
