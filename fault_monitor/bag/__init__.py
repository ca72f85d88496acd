"""Bags for every tool of the project: one MCAP writer, and readers for every rosbag format users have.

    with open_bag(path) as reader:   # rosbag2 directory, .mcap, .db3 or ROS 1 .bag
        for m in reader: ...          # BagMessage: topic, type_name, log_time_ns, publish_time_ns, data (ROS 2 CDR)
        reader.topics()               # {topic: ChannelInfo(type_name, qos, decodable, reason)}
        reader.report                 # ReadReport: complete, messages, skipped, lost, bytes_lost, damage, warnings

Accepted formats (`open_bag` picks the reader from the path's content, fault_monitor.bag.formats):
  - MCAP file (.mcap, any writer): the project's reader (reader, records, stream), which
    reads complete, truncated or damaged files up to and past the damage;
  - rosbag2 sqlite3 file (.db3, schema versions of Foxy to Jazzy): through rosbags;
  - ROS 1 bag (.bag, v2.0, indexed, plain/bz2/lz4 chunks): through rosbags, each message
    converted to the ROS 2 type of the same name (sensor_msgs/JointState ->
    sensor_msgs/msg/JointState, Header's `seq` dropped: ros1); rosbags reads by the index, so
    reading stops at the first damaged chunk and what follows is counted lost;
  - rosbag2 directory (metadata.yaml + mcap or sqlite3 files, split bags, zstd file or
    message compression): directory.
A bag's message definitions are compared with the installed ones field by field (schema):
a warning only when fields really differ, not for another writer's comments or spelling.

Bad input never gives a traceback. Opening raises BagError, one line naming the file and the
problem, only when nothing can be read: not a bag (named by its first bytes), an empty or
unreadable file, a directory without metadata.yaml and without storage files, a metadata.yaml
whose files are all missing, an unknown storage plugin or compression, a ROS 1 bag without
index, a lone zstd-compressed storage file. Otherwise everything readable is read and the
report says the rest: damage with byte offsets and lengths, messages known lost per topic
(damaged chunks, missing split files, bytes that do not convert), skipped topics with the
reason (type not installed, not CDR, a ROS 1 connection of a type with no ROS 2 twin),
warnings (definitions that differ, no metadata.yaml). Message type names from a bag are
validated before anything is imported (fault_monitor.ros.msg_types). `decode_message`
decodes a message's bytes and returns None instead of raising on corrupt ones; the
vectorised JointState decoder (joint_states) never raises either.

writer   BagWriter: record, generate_bags and replay write through it
rosbag2  the conventions (profile, encodings, QoS YAML, rosbag2 metadata record)
cdr      exact CDR bytes from rclpy's serializer (zeroed padding, no trailing slack)
`python -m fault_monitor.bag BAG...` prints each bag's report.
"""

from fault_monitor.bag.decode import decode_message
from fault_monitor.bag.errors import BagError
from fault_monitor.bag.formats import open_bag, read_bag
from fault_monitor.bag.reader import BagReader
from fault_monitor.bag.report import BagMessage, ChannelInfo, Damage, ReadReport
from fault_monitor.bag.writer import BagWriter

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "ChannelInfo", "Damage", "ReadReport",
           "decode_message", "open_bag", "read_bag"]
