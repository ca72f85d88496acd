# Parameters of `monitor` with their defaults: generated from the node's parameter table
# by tools/write_param_yaml.py. Use:  ros2 run fault_monitor monitor --ros-args --params-file config/monitor.yaml
monitor:
  ros__parameters:
    # classifier model (.pt with its .json beside it); empty: the shipped models/dcnn.pt (read-only)
    model_path: ""
    # labels weigh the classes by their prior to this power: lower finds more faults sooner, and labels healthy neighbours of a fault more often (models/README.md: the measured trade), the same power for every class; 0: the raw network; negative: the model's own (class-wise for the shipped one: /diagnostics says which) (read-only)
    operating_point_alpha: -1.0
    # joints to monitor, in the model's joint order (read-only)
    joints: ["shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint"]
    # sensor stream (position = sensor, velocity, effort = torque) (read-only)
    joint_states_topic: "joint_states"
    # reference stream (position = reference, effort = commanded torque); without it: sensor-side diagnosis only (read-only)
    joint_commands_topic: "joint_commands"
    # 'auto': reliable, and best effort for a stream whose publisher offers only that (a driver's SensorDataQoS; lost samples count as gaps); 'reliable': never best effort (/diagnostics names a publisher it cannot receive); 'best_effort': from the start (read-only)
    input_reliability: "auto"
    # seconds a stream may have a matched publisher and no message before it is subscribed again (a DDS reader left unfed, e.g. after a restart), twice as long after each attempt that brings nothing, at most 60 s (read-only)
    input_stall_timeout: 5.0
    # ms of sensor time between classifications
    hop_ms: 50
    # consecutive agreeing confident windows before the label changes
    debounce: 3
    # below this probability a window is WARN and does not count
    confidence_threshold: 0.6
    # seconds without /joint_states before every joint is STALE
    stale_timeout: 0.5
    # hardware_id of every status (read-only)
    robot_name: "aubo_i3"
    # URDF of the arm for the residual front end: a file path or the URDF text; empty: the shipped models/aubo_i3.urdf until /robot_description publishes one (read-only)
    robot_description: ""
    # std_msgs/String topic with the URDF (transient local, robot_state_publisher's convention); used when robot_description is empty (read-only)
    robot_description_topic: "robot_description"
    # the arm's identified dynamics (`calibrate` on a healthy bag, JSON); empty: the URDF's inertias with friction and armature below (read-only)
    calibration: ""
    # payload at the flange as configured on the controller, 0..rated_payload_kg (read-only)
    payload_kg: 0.0
    # the arm's rated payload (a larger payload_kg is refused) (read-only)
    rated_payload_kg: 3.0
    # viscous joint friction per joint, N m s/rad (read-only)
    friction: [8.0, 8.0, 6.0, 1.5, 1.5, 1.5]
    # reflected rotor inertia per joint, kg m^2 (read-only)
    armature: [0.2, 0.2, 0.12, 0.03, 0.03, 0.03]
    # seconds between /diagnostics messages (read-only)
    diagnostics_period: 1.0
    # 'events' (rclpy.experimental.EventsExecutor, measured cheaper) or 'single' (read-only)
    executor: "events"
    # standard ROS parameter; true: the node clock follows /clock, which stamps /diagnostics; labels are in sensor time (the /joint_states stamps) either way and the stale timeout runs on the wall clock
    use_sim_time: false
