"""The QoS of the monitor's topics: one definition for the node, docs/parameters.md and the tests.

/fault_label is reliable and transient local with 100 messages of history, 5 s of hops at
the default 50 ms: a dashboard or recorder that joins late and asks for transient local gets
the recent labels at once; a volatile subscriber (rqt, `ros2 topic echo`) matches as well.
/diagnostics keeps diagnostic_updater's profile (reliable, volatile, depth 10), so
diagnostic_aggregator and rqt_robot_monitor subscribe to it as to any other node's.
rclpy.qos needs no ROS context.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LABEL_HISTORY = 100
FAULT_LABEL_QOS = QoSProfile(depth=LABEL_HISTORY, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Reliable like sim_joint and ros2_control's joint_state_broadcaster; 1 s deep at 1 kHz to ride
# out a scheduling hiccup without the middleware dropping samples.
JOINT_INPUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
