description: >
  Every fault class F1-F9 once, at nominal severity (sim_joint/faults.py), on the four
  inner joints: four concurrent faults from healthy, clear, then fault -> clear -> other
  fault on each of them, one direct fault -> fault transition (upperArm_joint F5 -> F6),
  and the two malfunctions (F7, F3) each alone, as they shake the whole arm. Default
  trajectory, 0.5 kg payload; wrist2_joint and wrist3_joint stay healthy throughout.
duration: 24.0
seed: 101
payload_kg: 0.5
faults:
  - {at: 1.5, joint: shoulder_joint, label: F1}
  - {at: 1.5, joint: upperArm_joint, label: F2}
  - {at: 2.0, joint: foreArm_joint, label: F8}
  - {at: 2.0, joint: wrist1_joint, label: F4}
  - {at: 5.0, joint: shoulder_joint, label: clear}
  - {at: 5.0, joint: upperArm_joint, label: clear}
  - {at: 5.5, joint: foreArm_joint, label: clear}
  - {at: 5.5, joint: wrist1_joint, label: clear}
  - {at: 7.0, joint: upperArm_joint, label: F5}
  - {at: 7.5, joint: wrist1_joint, label: F9}
  - {at: 10.5, joint: upperArm_joint, label: F6}
  - {at: 11.0, joint: wrist1_joint, label: clear}
  - {at: 14.0, joint: upperArm_joint, label: clear}
  - {at: 15.0, joint: shoulder_joint, label: F7}
  - {at: 18.0, joint: shoulder_joint, label: clear}
  - {at: 19.5, joint: foreArm_joint, label: F3}
  - {at: 22.5, joint: foreArm_joint, label: clear}
