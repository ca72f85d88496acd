"""Live playback (`replay BAG --live`): the bag's messages published on their topics at the recorded rate.

Like `ros2 bag play`: each decodable topic gets a publisher with the QoS the recorder was
offered (fault_monitor.bag.rosbag2.replay_offer), messages go out as their raw CDR bytes,
paced by log time x --speed against the wall clock, so a running `monitor` can be tested
from a bag. Playback waits (up to --wait-for-subscribers s) until every topic is matched:
messages sent before that are lost on volatile topics.
"""

from __future__ import annotations

import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException

from fault_monitor.bag import open_bag
from fault_monitor.bag.rosbag2 import replay_offer
from fault_monitor.ros.msg_types import message_class

SETTLE_S = 0.2     # matched on our side; give the other side's reader a moment too


def wait_for_subscribers(publishers: dict, timeout_s: float) -> bool:
    """Until every publisher is matched by a subscriber, at most timeout_s; True when all matched."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(pub.get_subscription_count() > 0 for pub in publishers.values()):
            time.sleep(SETTLE_S)
            return True
        time.sleep(0.05)
    return False


def _play_once(bag: Path, publishers: dict, speed: float) -> bool:
    """One pass over the bag, deadline-paced; False when ROS shut down meanwhile."""
    start_wall, first_log = time.perf_counter(), None
    with open_bag(bag) as reader:
        for m in reader:
            pub = publishers.get(m.topic)
            if pub is None:
                continue
            if first_log is None:
                first_log = m.log_time_ns
            delay = start_wall + (m.log_time_ns - first_log) / 1e9 / speed - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            pub.publish(m.data)
            if not rclpy.ok():
                return False
    return True


def replay_live(bag: Path, speed: float, topic_map: dict[str, str], loop: bool = False,
                wait_s: float = 10.0) -> int:
    """Publish the bag's messages at the recorded rate x speed; 0 when done or interrupted."""
    rclpy.init()
    node = rclpy.create_node("replay")
    try:
        with open_bag(bag) as probe:
            channels = probe.topics()
        publishers = {source: node.create_publisher(message_class(info.type_name), topic_map.get(source, source),
                                                    replay_offer(info.qos))
                      for source, info in channels.items() if info.decodable}
        node.get_logger().info(f"playing {bag} at x{speed:g}: {', '.join(topic_map.get(t, t) for t in publishers)}")
        if not wait_for_subscribers(publishers, wait_s):
            unmatched = [topic_map.get(t, t) for t, pub in publishers.items() if pub.get_subscription_count() == 0]
            node.get_logger().warning(f"no subscriber on {', '.join(unmatched)} after {wait_s:g} s; playing anyway")
        while _play_once(bag, publishers, speed) and loop:
            pass
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
