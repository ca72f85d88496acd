<?xml version="1.0"?>
<!--
  AUBO i3, 6 revolute joints, 625 mm reach, rated payload 3 kg.
  Written for fault_monitor from the parameter tables in shared/reference/aubo_i3.md
  (kinematics and inertias as published in the manufacturer's ROS description).

  Limits:
    position  : +-3.05 rad on every joint (manufacturer).
    velocity  : 1.5 rad/s shoulder/upperArm/foreArm, 1.3 rad/s wrists (manufacturer,
                MoveIt joint_limits.yaml; accelerations 30 and 25 rad/s^2 are kept in
                sim_joint/robot.py because URDF has no acceleration field).
    effort    : CHOSEN by this project (the source gives effort="0"): 100 N.m for
                shoulder, upperArm and foreArm, 30 N.m for the three wrist joints, the
                order of the i-series joint modules' peak torques. sim_joint saturates
                the actuator torque at these values.
  The flange frame (tool0) sits on the wrist3_Link origin; payloads are attached there.
-->
<robot name="aubo_i3">
  <link name="world"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <inertial>
      <origin xyz="2.1698e-06 0.00017917 0.036984" rpy="0 1.5708 0"/>
      <mass value="0.97332"/>
      <inertia ixx="0.0015063" ixy="0" ixz="0" iyy="0.0014907" iyz="0" izz="0.0019063"/>
    </inertial>
  </link>

  <joint name="shoulder_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_Link"/>
    <origin xyz="0 0 0.157" rpy="0 0 3.1416"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.5" effort="100"/>
  </joint>
  <link name="shoulder_Link">
    <inertial>
      <origin xyz="-2.9523e-07 0.0037104 -0.0023315" rpy="0 0 0"/>
      <mass value="1.173"/>
      <inertia ixx="0.0026259" ixy="0" ixz="0" iyy="0.0025333" iyz="0" izz="0.0016014"/>
    </inertial>
  </link>

  <joint name="upperArm_joint" type="revolute">
    <parent link="shoulder_Link"/>
    <child link="upperArm_Link"/>
    <origin xyz="0 0.119 0" rpy="-1.5708 -1.5708 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.5" effort="100"/>
  </joint>
  <link name="upperArm_Link">
    <inertial>
      <origin xyz="0.1186 1.7713e-06 0.0063972" rpy="0 0 0"/>
      <mass value="2.7791"/>
      <inertia ixx="0.0046752" ixy="0" ixz="0.00015757" iyy="0.040156" iyz="0" izz="0.038401"/>
    </inertial>
  </link>

  <joint name="foreArm_joint" type="revolute">
    <parent link="upperArm_Link"/>
    <child link="foreArm_Link"/>
    <origin xyz="0.266 0 0" rpy="3.1416 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.5" effort="100"/>
  </joint>
  <link name="foreArm_Link">
    <inertial>
      <origin xyz="0.15095 3.6355e-05 0.1001" rpy="0 0 0"/>
      <mass value="1.5214"/>
      <inertia ixx="0.0014873" ixy="0" ixz="-0.00055006" iyy="0.016144" iyz="0" izz="0.015711"/>
    </inertial>
  </link>

  <joint name="wrist1_joint" type="revolute">
    <parent link="foreArm_Link"/>
    <child link="wrist1_Link"/>
    <origin xyz="0.2565 0 0" rpy="3.1416 0 1.5708"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.3" effort="30"/>
  </joint>
  <link name="wrist1_Link">
    <inertial>
      <origin xyz="-7.0582e-05 -0.0015345 -0.0029597" rpy="0 0 0"/>
      <mass value="0.63348"/>
      <inertia ixx="0.0009362" ixy="0" ixz="0" iyy="0.00051333" iyz="0" izz="0.00090515"/>
    </inertial>
  </link>

  <joint name="wrist2_joint" type="revolute">
    <parent link="wrist1_Link"/>
    <child link="wrist2_Link"/>
    <origin xyz="0 0.1025 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.3" effort="30"/>
  </joint>
  <link name="wrist2_Link">
    <inertial>
      <origin xyz="7.0582e-05 0.0015345 -0.0029597" rpy="0 0 0"/>
      <mass value="0.63348"/>
      <inertia ixx="0.0009362" ixy="0" ixz="0" iyy="0.00051333" iyz="7.4602e-06" izz="0.00090515"/>
    </inertial>
  </link>

  <joint name="wrist3_joint" type="revolute">
    <parent link="wrist2_Link"/>
    <child link="wrist3_Link"/>
    <origin xyz="0 -0.094 0" rpy="1.5708 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.3" effort="30"/>
  </joint>
  <link name="wrist3_Link">
    <inertial>
      <origin xyz="8.8789e-10 0.00040506 -0.01865" rpy="0 0 0"/>
      <mass value="0.13713"/>
      <inertia ixx="6.1911e-05" ixy="0" ixz="0" iyy="5.9471e-05" iyz="2.8126e-07" izz="9.7957e-05"/>
    </inertial>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="wrist3_Link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
