"""Message Data to many foxglove.websocket.v1 clients: each batch is framed once per way of numbering.

A Message Data frame names the client's own subscription id, so two clients get the same
bytes exactly when they number the batch's channels alike (the same Foxglove layout does).
Clients are grouped by their subscriptions; each batch is framed and joined once per group
and that one bytes object is written to every member, so five viewers of one layout cost one
encoding, not five. The batch keeps the order the messages arrived in.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass, field

from fault_monitor.dashboards.foxglove_protocol import MESSAGE_DATA_HEADER, ServerOpcode
from fault_monitor.dashboards.foxglove_v1 import V1Connection

_SHORT = struct.Struct("!BB")
_MEDIUM = struct.Struct("!BBH")
_LONG = struct.Struct("!BBQ")

Batch = list[tuple[int, int, bytes]]   # (channel id, receive time ns, CDR payload), in arrival order


def binary_frame_header(length: int) -> bytes:
    """RFC 6455 header of an unmasked, unfragmented binary frame (server to client)."""
    if length < 126:
        return _SHORT.pack(0x82, length)
    if length < 1 << 16:
        return _MEDIUM.pack(0x82, 126, length)
    return _LONG.pack(0x82, 127, length)


def message_data_frames(batch: Batch, subscription_of: dict[int, int]) -> tuple[list[bytes], list[int]]:
    """Return the WebSocket frames of the batch's messages on subscribed channels, and the channel of each.

    `subscription_of` maps channel id -> the client's subscription id.
    """
    frames, channels = [], []
    header, opcode = MESSAGE_DATA_HEADER.pack, ServerOpcode.MESSAGE_DATA
    for channel_id, receive_ns, payload in batch:
        subscription_id = subscription_of.get(channel_id)
        if subscription_id is not None:
            frames.append(binary_frame_header(MESSAGE_DATA_HEADER.size + len(payload))
                          + header(opcode, subscription_id, receive_ns) + payload)
            channels.append(channel_id)
    return frames, channels


@dataclass
class Group:
    """Clients whose subscriptions are numbered alike."""

    subscription_of: dict[int, int]                  # channel id -> subscription id
    members: list[V1Connection] = field(default_factory=list)


def group_clients(clients: Iterable[V1Connection]) -> list[Group]:
    groups: dict[frozenset, Group] = {}
    for client in clients:
        subscriptions = client.session.subscriptions   # subscription id -> channel id
        if not subscriptions:
            continue
        key = frozenset(subscriptions.items())
        group = groups.get(key)
        if group is None:
            group = groups[key] = Group({channel: sub for sub, channel in subscriptions.items()})
        group.members.append(client)
    return list(groups.values())


def deliver(groups: list[Group], batch: Batch) -> None:
    """Frame the batch once per group and hand the same bytes to each member."""
    for group in groups:
        frames, channels = message_data_frames(batch, group.subscription_of)
        if frames:
            data = b"".join(frames)
            for client in group.members:
                client.send_data(data, frames, channels)
