"""MCAP bags in rosbag2's format: one writer and one reader for every tool of the project.

writer   BagWriter: record, generate_bags and replay write through it
reader   BagReader: reads complete, truncated or damaged files and reports what it lost
rosbag2  the conventions (profile, encodings, QoS YAML, rosbag2 metadata record)
cdr      exact CDR bytes from rclpy's serializer (zeroed padding, no trailing slack)
"""

from fault_monitor.bag.errors import BagError
from fault_monitor.bag.reader import BagMessage, BagReader, ChannelInfo, Damage, ReadReport, read_bag
from fault_monitor.bag.writer import BagWriter

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "ChannelInfo", "Damage", "ReadReport", "read_bag"]
