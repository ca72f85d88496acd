"""The robot configuration a bag records about itself: rosbag2 `custom_data`, read before the replay starts.

The residual model needs the payload the controller was told. `generate_bags` writes it as
`payload_kg` in the bag's rosbag2 metadata (MCAP metadata record "rosbag2", or metadata.yaml
of a bag directory). The MCAP record sits at the end of the file, so it is read through
the file's summary (mcap's seeking reader); a truncated bag has no summary and so no
metadata until it has been read through, and replay then says the payload is unknown.
Nothing here raises: unreadable metadata is {} with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from fault_monitor.bag import rosbag2

PAYLOAD_KEY = "payload_kg"
METADATA_FILE = "metadata.yaml"


@dataclass(frozen=True)
class Payload:
    kg: float
    source: str         # "--payload", "bag metadata", or "assumed (...)"
    note: str = ""      # what the report says about it ("" when nothing needs saying)


def custom_data(bag: Path) -> tuple[dict[str, str], str]:
    """(custom_data, '') or ({}, why none could be read)."""
    try:
        if bag.is_dir() or bag.name == METADATA_FILE:
            return _directory(bag if bag.is_dir() else bag.parent)
        with open(bag, "rb") as f:
            head = f.read(8)
        if not head.startswith(b"\x89MCAP"):
            return {}, "this storage format carries no rosbag2 custom_data that replay reads"
        return _mcap(bag)
    except Exception as exc:  # noqa: BLE001 - metadata is a courtesy: any failure means "not recorded"
        return {}, f"its metadata is unreadable ({type(exc).__name__}: {str(exc)[:120]})"


def _directory(directory: Path) -> tuple[dict[str, str], str]:
    path = directory / METADATA_FILE
    if not path.is_file():
        return {}, f"no {METADATA_FILE}"
    data = yaml.safe_load(path.read_text(encoding="utf-8", errors="replace"))
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    values = info.get("custom_data") if isinstance(info, dict) else None
    return ({str(k): str(v) for k, v in values.items()}, "") if isinstance(values, dict) else ({}, "")


def _mcap(path: Path) -> tuple[dict[str, str], str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            return {}, "the bag has no summary (truncated?), so its metadata is not reachable before reading it"
        for record in reader.iter_metadata():
            if record.name == rosbag2.METADATA_NAME and rosbag2.METADATA_KEY in record.metadata:
                meta = rosbag2.parse_serialized_metadata(record.metadata[rosbag2.METADATA_KEY])
                values = meta.get("custom_data") or {}
                return {str(k): str(v) for k, v in values.items()}, ""
    return {}, "the bag has no rosbag2 metadata record"


def resolve_payload(requested: float | None, bag: Path, needed: bool) -> Payload:
    """Return the payload the residual model is built with: --payload, else the bag's, else 0 (noted)."""
    if requested is not None:
        return Payload(requested, "--payload")
    values, why = custom_data(bag)
    text = values.get(PAYLOAD_KEY)
    if text is not None:
        try:
            kg = float(text)
        except ValueError:
            kg = math.nan
        if math.isfinite(kg) and kg >= 0:
            return Payload(kg, "bag metadata")
        why = f"its metadata says {PAYLOAD_KEY}={text!r}, which is no mass"
    if not needed:
        return Payload(0.0, "not used", "")
    reason = why or f"the bag's metadata records no {PAYLOAD_KEY}"
    return Payload(0.0, "assumed", f"payload: 0 kg assumed ({reason}); the residual model needs the payload the "
                                   "controller was told: pass --payload KG")
