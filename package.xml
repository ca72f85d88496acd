<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fault_monitor</name>
  <version>0.1.0</version>
  <description>
    Online sensor and actuator fault diagnosis for robot joints with a deep 1-D CNN
    (after Pan, Qu and Peng, Entropy 2021), with a Pinocchio-simulated AUBO i3
    (sim_joint), MCAP record/replay and dashboards.
  </description>
  <maintainer email="fault-monitor@example.com">fault_monitor developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <!-- Not in rosdep's default keys under these names; installed from PyPI (requirements.txt):
       torch (python3-torch), pin (pinocchio), mcap, mcap-ros2-support, foxglove-sdk, rosbags,
       onnx and onnxruntime (optional: inference falls back to torch); lz4 and ray are imported
       only by the features that need them. -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-torch</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
