"""The `monitor` node's parameters: one table for declaration, validation, --help and docs."""

from __future__ import annotations

import math

from fault_monitor.labels import MAX_ALPHA
from fault_monitor.robot_model import DEFAULT_ARMATURE, DEFAULT_VISCOUS_FRICTION, RATED_PAYLOAD_KG
from fault_monitor.ros.input_reliability import reliability_mode_problem
from fault_monitor.ros.input_stall import DEFAULT_AFTER_S, MAX_WAIT_S
from fault_monitor.ros.params import ParamSpec, in_range

DEFAULT_JOINTS = ["shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint",
                  "wrist3_joint"]


def _joint_list(value: object) -> str | None:
    names = list(value)  # type: ignore[arg-type]
    if not names or any(not n for n in names):
        return "needs at least one non-empty joint name"
    if len(set(names)) != len(names):
        return f"has duplicate names: {names}"
    return None


def _per_joint(value: object) -> str | None:
    values = list(value)  # type: ignore[arg-type]
    if not values or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in values):
        return f"needs one finite value >= 0 per joint, got {values}"
    return None


MODEL_ALPHA = -1.0   # operating_point_alpha below 0: keep the model's own operating point
ALPHA_RANGE = in_range(MODEL_ALPHA, MAX_ALPHA)

PARAMETERS = [
    ParamSpec("model_path", "", "classifier model (.pt with its .json beside it); empty: the shipped "
              "models/dcnn.pt", read_only=True),
    ParamSpec("operating_point_alpha", MODEL_ALPHA, "labels weigh the classes by their prior to this power: "
              "lower finds more faults sooner, and labels healthy neighbours of a fault more often (models/README.md: "
              "the measured trade), the same power for every class; 0: the raw network; negative: the model's own "
              "(class-wise for the shipped one: /diagnostics says which)", ALPHA_RANGE, read_only=True),
    ParamSpec("joints", DEFAULT_JOINTS, "joints to monitor, in the model's joint order", _joint_list, True),
    ParamSpec("joint_states_topic", "joint_states", "sensor stream (position = sensor, velocity, effort = torque)",
              read_only=True),
    ParamSpec("joint_commands_topic", "joint_commands", "reference stream (position = reference, effort = "
              "commanded torque); without it: sensor-side diagnosis only", read_only=True),
    ParamSpec("input_reliability", "auto", "'auto': reliable, and best effort for a stream whose publisher offers "
              "only that (a driver's SensorDataQoS; lost samples count as gaps); 'reliable': never best effort "
              "(/diagnostics names a publisher it cannot receive); 'best_effort': from the start",
              reliability_mode_problem, read_only=True),
    ParamSpec("input_stall_timeout", DEFAULT_AFTER_S, "seconds a stream may have a matched publisher and no "
              "message before it is subscribed again (a DDS reader left unfed, e.g. after a restart), twice as long "
              "after each attempt that brings nothing, at most 60 s", in_range(0.1, MAX_WAIT_S), read_only=True),
    ParamSpec("hop_ms", 50, "ms of sensor time between classifications", in_range(1, 1000)),
    ParamSpec("debounce", 3, "consecutive agreeing confident windows before the label changes", in_range(1, 100)),
    ParamSpec("confidence_threshold", 0.6, "below this probability a window is WARN and does not count",
              in_range(0.0, 1.0)),
    ParamSpec("stale_timeout", 0.5, "seconds without /joint_states before every joint is STALE",
              in_range(0.01, 3600.0)),
    ParamSpec("robot_name", "aubo_i3", "hardware_id of every status", read_only=True),
    ParamSpec("robot_description", "", "URDF of the arm for the residual front end: a file path or the URDF text; "
              "empty: the shipped models/aubo_i3.urdf until /robot_description publishes one", read_only=True),
    ParamSpec("robot_description_topic", "robot_description", "std_msgs/String topic with the URDF (transient "
              "local, robot_state_publisher's convention); used when robot_description is empty", read_only=True),
    ParamSpec("calibration", "", "the arm's identified dynamics (`calibrate` on a healthy bag, JSON); empty: the "
              "URDF's inertias with friction and armature below", read_only=True),
    ParamSpec("payload_kg", 0.0, "payload at the flange as configured on the controller, 0..rated_payload_kg",
              in_range(0.0, 1000.0), read_only=True),
    ParamSpec("rated_payload_kg", RATED_PAYLOAD_KG, "the arm's rated payload (a larger payload_kg is refused)",
              in_range(0.0, 1000.0), read_only=True),
    ParamSpec("friction", list(DEFAULT_VISCOUS_FRICTION), "viscous joint friction per joint, N m s/rad",
              _per_joint, read_only=True),
    ParamSpec("armature", list(DEFAULT_ARMATURE), "reflected rotor inertia per joint, kg m^2", _per_joint,
              read_only=True),
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", in_range(0.05, 3600.0),
              read_only=True),
    ParamSpec("executor", "events", "'events' (rclpy.experimental.EventsExecutor, measured cheaper) or 'single'",
              lambda v: None if v in ("events", "single") else f"must be 'events' or 'single', got {v!r}", True),
    ParamSpec("use_sim_time", False, "standard ROS parameter; true: the node clock follows /clock, which stamps "
              "/diagnostics; labels are in sensor time (the /joint_states stamps) either way and the stale timeout "
              "runs on the wall clock"),
]
RUNTIME = {"hop_ms": "hop", "debounce": "debounce", "confidence_threshold": "confidence_threshold",
           "stale_timeout": "stale_timeout_s"}
