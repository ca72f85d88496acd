description: >
  Every fault class F1-F9 again, each on another joint than in faults_a (F9 on two),
  with severities off the nominal values, a 2 kg payload and a slower, smaller
  reference: four concurrent faults from healthy, clear, three more with one direct
  transition (foreArm_joint F5 -> F9), then the malfunctions F7 and F3 each alone.
duration: 24.0
seed: 202
payload_kg: 2.0
trajectory:
  amplitude: [0.25, 0.20, 0.20, 0.25, 0.25, 0.30]
  frequency: [0.15, 0.20, 0.25, 0.30, 0.20, 0.25]
faults:
  - {at: 1.5, joint: wrist1_joint, label: F2, sensor_offset: -0.026}
  - {at: 1.5, joint: upperArm_joint, label: F8, sensor_offset: 0.03, actuator_offset: -3.0}
  - {at: 2.0, joint: wrist2_joint, label: F4, actuator_gain: 0.7}
  - {at: 2.0, joint: wrist3_joint, label: F1, sensor_gain: 0.85}
  - {at: 5.0, joint: wrist1_joint, label: clear}
  - {at: 5.0, joint: upperArm_joint, label: clear}
  - {at: 5.5, joint: wrist2_joint, label: clear}
  - {at: 5.5, joint: wrist3_joint, label: clear}
  - {at: 7.0, joint: foreArm_joint, label: F5, sensor_gain: 0.93, actuator_gain: 0.75}
  - {at: 7.0, joint: wrist1_joint, label: F6, actuator_offset: 1.0}
  - {at: 7.5, joint: upperArm_joint, label: F9, sensor_gain: 0.9, actuator_offset: 4.0}
  - {at: 10.5, joint: foreArm_joint, label: F9}
  - {at: 10.5, joint: wrist1_joint, label: clear}
  - {at: 11.0, joint: upperArm_joint, label: clear}
  - {at: 14.0, joint: foreArm_joint, label: clear}
  - {at: 15.0, joint: wrist2_joint, label: F7}
  - {at: 18.0, joint: wrist2_joint, label: clear}
  - {at: 19.5, joint: shoulder_joint, label: F3}
  - {at: 22.5, joint: shoulder_joint, label: clear}
