"""sim_joint: a Pinocchio-simulated AUBO i3 with sensor and actuator faults injected in the loop.

The simulation (robot, mismatch, trajectory, faults, integrator, simulator, protocols) imports
no ROS code; `node` streams it over ROS 2 at 1 kHz and `generate_dataset` writes it offline.
"""
