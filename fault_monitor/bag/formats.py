"""`open_bag(path)`: the reader for whatever bag a user has, chosen by what the path holds.

    with open_bag("run") as reader:          # a directory, .mcap, .db3 or .bag
        for m in reader: ...                  # BagMessage: ROS 2 CDR bytes in m.data
        reader.topics(); reader.report        # as fault_monitor.bag.reader.BagReader

A file is recognised by its first bytes, not its name: MCAP magic -> the project's MCAP
reader (damage tolerant); "SQLite format 3" -> rosbag2 sqlite3 through rosbags; "#ROSBAG
V2.0" -> ROS 1 through rosbags, converted to ROS 2 CDR. A directory (or its metadata.yaml)
-> the rosbag2 directory reader. Anything else raises BagError naming the file and what it
starts with.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from fault_monitor.bag.directory import METADATA_FILE, DirectoryBagReader
from fault_monitor.bag.errors import BagError
from fault_monitor.bag.reader import BagReader, Transform
from fault_monitor.bag.records import MAGIC
from fault_monitor.bag.report import BagMessage, ReadReport
from fault_monitor.bag.rosbags_readers import ROS1_MAGIC, SQLITE_MAGIC, Ros1BagReader, Sqlite3BagReader

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_BY_SUFFIX = {".mcap": BagReader, ".db3": Sqlite3BagReader, ".bag": Ros1BagReader}


def open_file(path: str | Path, topics: Iterable[str] | None = None, *, transform: Transform | None = None):
    """Return the reader for one storage file, by its content (BagError if it is no bag file)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except IsADirectoryError:
        raise BagError(f"{path}: a directory, not a bag file") from None
    except OSError as exc:
        raise BagError(f"{path}: cannot read ({exc.strerror})") from None
    for magic, reader in ((MAGIC, BagReader), (SQLITE_MAGIC, Sqlite3BagReader), (ROS1_MAGIC, Ros1BagReader)):
        if head.startswith(magic):
            return reader(path, topics, transform=transform)
    if head.startswith(ZSTD_MAGIC):
        raise BagError(f"{path}: a zstd-compressed file (rosbag2 file compression): open the bag directory that "
                       f"holds it and its {METADATA_FILE}, or inflate it first (zstd -d)")
    reader = _BY_SUFFIX.get(path.suffix)
    if reader is not None:  # its own error says what the file should have started with
        return reader(path, topics, transform=transform)
    raise BagError(f"{path}: not a bag (starts with {head[:16]!r}): expected an MCAP file, a rosbag2 sqlite3 "
                   f"(.db3) file, a ROS 1 .bag or a rosbag2 directory with {METADATA_FILE}")


def open_bag(path: str | Path, topics: Iterable[str] | None = None):
    """Open a reader for a rosbag2 directory, an .mcap, a .db3 or a ROS 1 .bag (see module doc)."""
    path = Path(path)
    if path.is_dir():
        return DirectoryBagReader(path, topics, open_file=open_file)
    if path.name == METADATA_FILE and path.is_file():
        return DirectoryBagReader(path.parent, topics, open_file=open_file)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    return open_file(path, topics)


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> tuple[list[BagMessage], ReadReport]:
    """All messages of a bag in memory, with the report (small bags, tests, tools)."""
    with open_bag(path, topics) as reader:
        messages = list(reader)
        return messages, reader.report
