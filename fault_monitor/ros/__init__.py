"""The ROS 2 side of fault_monitor: node glue, parameters, environment, message types.

Importing this package imports no rclpy: `env` runs before the venv exists (the Makefile
claims a ROS domain with it), and the plain-Python pipeline never imports from here.

env              a private ROS domain per run, localhost-only DDS
run              run_node: one way to start, spin and stop every node
callback_guard   a failing callback is logged once, counted, and does not kill the node
params           parameter tables: declaration, descriptors with ranges, validation, --help
qos              the QoS of the monitor's topics
msg_types        message classes and ros2msg schema text by type name
stamps           builtin_interfaces/Time and DiagnosticStatus.level <-> integers
fault_label      the /fault_label and /fault_truth contracts (DiagnosticArray)
monitor_diagnostics  the monitor's /diagnostics content
monitor_node     the `monitor` node
record_node      the `record` node
"""
