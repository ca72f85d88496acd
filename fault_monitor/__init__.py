"""fault_monitor: online sensor/actuator fault diagnosis for robot joints with a deep 1-D CNN.

The pipeline modules (labels, fusion, windows, pipeline, classifiers) import no ROS code;
the ROS nodes (monitor_node, replay, record, dashboards) are thin wrappers around them.
"""

__version__ = "0.1.0"
