"""rosbag2's conventions for MCAP files (Jazzy, bag metadata version 9), in one place.

What `ros2 bag info/play` (rosbag2_storage_mcap) and Foxglove read from a bare .mcap
file, with no metadata.yaml beside it:
  header profile        "ros2"
  schema                name "pkg/msg/Type", encoding "ros2msg", data = the full
                        concatenated .msg text (fault_monitor.ros.msg_types.message_definition)
  channel               message encoding "cdr"; metadata "offered_qos_profiles" (the
                        YAML dump of a list of QoS mappings, below) and "topic_type_hash"
                        (RIHS01_...)
  metadata record       name "rosbag2", key "serialized_metadata": the YAML of the bag's
                        BagMetadata (version 9); written when the bag opens and again
                        when it closes, and readers take the last one
  summary               schemas, channels, statistics (message counts per channel:
                        `ros2 bag info` reads them), chunk indexes, metadata indexes
A QoS mapping (rosbag2 v9, rmw policy names in lower case, durations as sec/nsec):
  {history: keep_last, depth: 10, reliability: reliable, durability: volatile,
   deadline: {sec: 0, nsec: 0}, lifespan: ..., liveliness: automatic,
   liveliness_lease_duration: ..., avoid_ros_namespace_conventions: false}
Checked against ros2/rosbag2 (rosbag2_storage_mcap/src/mcap_storage.cpp,
rosbag2_storage/src/rosbag2_storage/qos.cpp, rosbag2_storage/yaml.hpp).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from functools import lru_cache
from pathlib import Path

import yaml

from fault_monitor.bag.errors import BagError, one_line
from fault_monitor.ros.msg_types import split_type_name

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
METADATA_VERSION = 9
STORAGE_IDENTIFIER = "mcap"
QOS_KEY = "offered_qos_profiles"
TYPE_HASH_KEY = "topic_type_hash"
DEFAULT_ROS_DISTRO = "jazzy"
QOS_FIELDS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
              "liveliness_lease_duration", "avoid_ros_namespace_conventions")
_POLICY_FIELDS = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "best_available", "unknown"),
    "durability": ("system_default", "transient_local", "volatile", "best_available", "unknown"),
    "liveliness": ("system_default", "automatic", "manual_by_topic", "best_available", "unknown"),
}
_DURATION_FIELDS = ("deadline", "lifespan", "liveliness_lease_duration")


# libyaml's loader where PyYAML has it: a channel's QoS YAML is parsed for every channel of every bag opened
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class Rosbag2FormatError(BagError):
    pass


def load_yaml(text: str):
    """yaml.safe_load, with libyaml when available (yaml.YAMLError on bad input)."""
    return yaml.load(text, Loader=_SAFE_LOADER)  # noqa: S506 - a safe loader


def _duration(value) -> dict[str, int]:
    """Convert an rclpy Duration, nanoseconds (int) or {sec, nsec} to rosbag2's {sec, nsec}."""
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = int(value) if isinstance(value, int) else int(value.nanoseconds)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_mapping(profile) -> dict:
    """One QoS profile (rclpy QoSProfile, or a mapping already in rosbag2 form) as rosbag2 writes it."""
    if isinstance(profile, Mapping):
        missing = [k for k in QOS_FIELDS if k not in profile]
        if missing:
            raise Rosbag2FormatError(f"QoS mapping lacks {missing}; expected the fields {list(QOS_FIELDS)}")
        out = {k: profile[k] for k in QOS_FIELDS}
    else:
        out = {
            "history": profile.history.name.lower(), "depth": int(profile.depth),
            "reliability": profile.reliability.name.lower(), "durability": profile.durability.name.lower(),
            "deadline": profile.deadline, "lifespan": profile.lifespan,
            "liveliness": profile.liveliness.name.lower(),
            "liveliness_lease_duration": profile.liveliness_lease_duration,
            "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
        }
    for key in _DURATION_FIELDS:
        out[key] = _duration(out[key])
    for key, allowed in _POLICY_FIELDS.items():
        if out[key] not in allowed:
            raise Rosbag2FormatError(f"QoS {key} {out[key]!r}; expected one of {allowed}")
    out["depth"] = int(out["depth"])
    out["avoid_ros_namespace_conventions"] = bool(out["avoid_ros_namespace_conventions"])
    return out


def qos_yaml(profiles: Iterable) -> str:
    """Return the channel metadata value `offered_qos_profiles`: YAML of the list of profiles."""
    items = [qos_mapping(p) for p in profiles]
    if not items:
        return ""  # rosbag2 reads "" as no recorded offer
    return yaml.safe_dump(items, default_flow_style=False, sort_keys=False).rstrip("\n")


def parse_qos_yaml(text: str) -> list[dict]:
    """Inverse of qos_yaml; Rosbag2FormatError names what is wrong."""
    if not text.strip():
        return []
    try:
        items = load_yaml(text)
    except yaml.YAMLError as exc:
        raise Rosbag2FormatError(f"offered_qos_profiles is not YAML ({one_line(exc)})") from None
    if not isinstance(items, list):
        raise Rosbag2FormatError("offered_qos_profiles must be a YAML list of QoS mappings")
    return [qos_mapping(item) if isinstance(item, Mapping) else _bad_qos(item) for item in items]


def _bad_qos(item) -> dict:
    raise Rosbag2FormatError(f"offered_qos_profiles entry {item!r} is not a mapping")


def default_qos() -> list[dict]:
    """Return the offer of `create_publisher(type, topic, 10)`: keep_last 10, reliable, volatile."""
    from rclpy.qos import QoSProfile

    return [qos_mapping(QoSProfile(depth=10))]


def replay_offer(recorded: Iterable[Mapping], min_depth: int = 10):
    """Return the QoS a player should offer for a topic recorded with these offers (rclpy QoSProfile).

    As rosbag2's adapt_offer_to_recorded_offers: when every recorded publisher agreed on
    reliability and durability, offer those (transient local keeps a late subscriber's
    /fault_truth); otherwise, or with nothing recorded, the default offer. History is
    keep_last with at least `min_depth`; deadline, lifespan and liveliness stay default
    (they change no delivery).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profiles = [qos_mapping(q) for q in recorded]
    depth = max([min_depth] + [p["depth"] for p in profiles if p["history"] == "keep_last"])
    offer = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    if profiles and len({(p["reliability"], p["durability"]) for p in profiles}) == 1:
        reliability, durability = profiles[0]["reliability"], profiles[0]["durability"]
        if reliability in ("reliable", "best_effort"):
            offer.reliability = ReliabilityPolicy[reliability.upper()]
        if durability in ("volatile", "transient_local"):
            offer.durability = DurabilityPolicy[durability.upper()]
    return offer


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01 hash of a type from its installed type description (share/<pkg>/msg/<Type>.json); '' if absent."""
    package, name = split_type_name(type_name)
    full = f"{package}/msg/{name}"
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        path = Path(prefix) / "share" / package / "msg" / f"{name}.json"
        if path.is_file():
            try:
                hashes = json.loads(path.read_text()).get("type_hashes", [])
            except (OSError, json.JSONDecodeError):
                return ""
            for entry in hashes:
                if entry.get("type_name") == full:
                    return str(entry.get("hash_string", ""))
    return ""


def ros_distro() -> str:
    return os.environ.get("ROS_DISTRO") or DEFAULT_ROS_DISTRO


def bag_metadata(file_name: str, topics: Sequence[Mapping], start_ns: int, end_ns: int,
                 custom_data: Mapping[str, str] | None = None) -> dict:
    """rosbag2's BagMetadata (v9) of a one-file MCAP bag.

    topics: one mapping per channel with name, type, qos (list of rosbag2 QoS mappings),
    type_hash and count. Keys in rosbag2's own order (yaml.hpp's encode).
    """
    count = sum(int(t["count"]) for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t["name"], "type": t["type"], "serialization_format": MESSAGE_ENCODING,
                                "offered_qos_profiles": [qos_mapping(q) for q in t["qos"]],
                                "type_description_hash": t["type_hash"]},
             "message_count": int(t["count"])}
            for t in topics],
        "compression_format": "",   # chunk compression is the storage's business, not rosbag2's
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ros_distro(),
    }


def serialized_metadata(metadata: Mapping) -> str:
    """Return the `serialized_metadata` value: YAML of the BagMetadata mapping (no wrapper key)."""
    return yaml.safe_dump(dict(metadata), default_flow_style=False, sort_keys=False)


def parse_serialized_metadata(text: str) -> dict:
    """Inverse of serialized_metadata, checking the fields rosbag2 requires for version 9."""
    try:
        data = load_yaml(text)
    except yaml.YAMLError as exc:
        raise Rosbag2FormatError(f"serialized_metadata is not YAML ({one_line(exc)})") from None
    if not isinstance(data, dict):
        raise Rosbag2FormatError("serialized_metadata is not a YAML mapping")
    required = ("version", "storage_identifier", "duration", "starting_time", "message_count",
                "topics_with_message_count", "relative_file_paths")
    missing = [k for k in required if k not in data]
    if missing:
        raise Rosbag2FormatError(f"serialized_metadata lacks {missing}")
    return data
