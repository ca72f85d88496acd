# Parameters of `sim_joint` with their defaults: generated from the node's parameter table
# by tools/write_param_yaml.py. Use:  ros2 run fault_monitor sim_joint --ros-args --params-file config/sim_joint.yaml
sim_joint:
  ros__parameters:
    # hardware_id written into /fault_truth (read-only)
    robot_name: "aubo_i3"
    # simulated seconds per wall-clock second (>1: faster than real time)
    speed: 1.0
    # stop after this many simulated seconds (0: run until stopped); a value below the time already simulated stops the node at once
    duration: 0.0
    # YAML fault schedule (see sim_joint/schedule.py); empty: none (read-only)
    schedule: ""
    # noise seed (read-only)
    seed: 0
    # payload at the flange (kg) (read-only)
    payload_kg: 0.0
    # multiplies every measurement-noise standard deviation (read-only)
    noise_scale: 1.0
    # reference amplitude per joint (rad) (read-only)
    amplitude: [0.3, 0.25, 0.25, 0.3, 0.3, 0.4]
    # reference frequency per joint (Hz) (read-only)
    frequency: [0.2, 0.25, 0.3, 0.25, 0.3, 0.2]
    # reference phase per joint (rad) (read-only)
    phase: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
    # reference offset per joint (rad) (read-only)
    offset: [0.0, -0.26179, 1.74532, 0.436, 1.57, 0.0]
    # seconds (simulated) between periodic /fault_truth messages
    truth_period: 1.0
    # standard ROS parameter, accepted and ignored: sim_joint is the clock (its stamps are its own simulated time, 1 ms per sample) and never reads /clock
    use_sim_time: false
    # inject on shoulder_joint: a label (F1..F10, or a name) with optional overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals
    fault.shoulder_joint: ""
    # inject on upperArm_joint: a label (F1..F10, or a name) with optional overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals
    fault.upperArm_joint: ""
    # inject on foreArm_joint: a label (F1..F10, or a name) with optional overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals
    fault.foreArm_joint: ""
    # inject on wrist1_joint: a label (F1..F10, or a name) with optional overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals
    fault.wrist1_joint: ""
    # inject on wrist2_joint: a label (F1..F10, or a name) with optional overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals
    fault.wrist2_joint: ""
    # inject on wrist3_joint: a label (F1..F10, or a name) with optional overrides, e.g. 'F6 actuator_offset=1.2'; 'clear' heals
    fault.wrist3_joint: ""
