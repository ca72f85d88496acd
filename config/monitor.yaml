# Parameters of `monitor` with their defaults: generated from the node's parameter table
# by tools/write_param_yaml.py. Use:  ros2 run fault_monitor monitor --ros-args --params-file config/monitor.yaml
monitor:
  ros__parameters:
    # classifier model (.pt with its .json beside it); empty: the shipped models/dcnn.pt (read-only)
    model_path: ""
    # joints to monitor, in the model's coefficient order (read-only)
    joints: ["shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint"]
    # sensor stream (position = sensor, effort = torque) (read-only)
    joint_states_topic: "joint_states"
    # reference stream (position = reference) (read-only)
    joint_commands_topic: "joint_commands"
    # ms of sensor time between classifications
    hop_ms: 50
    # consecutive agreeing confident windows before the label changes
    debounce: 3
    # below this probability a window is WARN and does not count
    confidence_threshold: 0.6
    # seconds without /joint_states before every joint is STALE
    stale_timeout: 0.5
    # hardware_id of every status
    robot_name: "aubo_i3"
    # seconds between /diagnostics messages (read-only)
    diagnostics_period: 1.0
    # 'events' (rclpy.experimental.EventsExecutor, measured cheaper) or 'single' (read-only)
    executor: "events"
