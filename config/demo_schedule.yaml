# `make demo`: faults injected into sim_joint, one class after another on different joints.
# Times are simulated seconds; each fault lasts 6 s, then the joint is healed.
faults:
  - {at: 4.0, joint: wrist1_joint, label: F6}       # actuator offset
  - {at: 10.0, joint: wrist1_joint, label: clear}
  - {at: 13.0, joint: upperArm_joint, label: F4}    # actuator gain
  - {at: 19.0, joint: upperArm_joint, label: clear}
  - {at: 22.0, joint: foreArm_joint, label: F2}     # sensor offset
  - {at: 28.0, joint: foreArm_joint, label: clear}
  - {at: 31.0, joint: shoulder_joint, label: F9}    # sensor gain + actuator offset
  - {at: 37.0, joint: shoulder_joint, label: clear}
  - {at: 40.0, joint: wrist3_joint, label: F7}      # actuator malfunction (limp)
  - {at: 46.0, joint: wrist3_joint, label: clear}
  - {at: 49.0, joint: wrist2_joint, label: F3}      # sensor malfunction (frozen encoder)
  - {at: 55.0, joint: wrist2_joint, label: clear}
