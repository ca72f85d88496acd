"""The Foxglove WebSocket protocol, server side, as plain data (no sockets, no ROS).

Spec: https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md (subprotocol
`foxglove.websocket.v1`). `foxglove.sdk.v1`, which foxglove-sdk's own server insists on,
is the same wire protocol under a new name (Foxglove, discussion foxglove/discussions#1131),
so one session class serves a client of either name. The bridge offers no optional
capability (no client publishing, parameters, services, assets): a client that asks for
one gets an error status naming what is missing, never a dropped connection.

`ClientSession` holds one client's subscriptions and turns each message the client sends
into an `Outcome`: the replies to send back, the channels it started or stopped
following, and a description of anything wrong with it (for the log and the counters).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import IntEnum

SUBPROTOCOL_V1 = "foxglove.websocket.v1"
SUBPROTOCOL_SDK = "foxglove.sdk.v1"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
UINT32_MAX = 2**32 - 1

# Client ops of the spec that need a capability this server does not advertise.
CAPABILITY_OF_OP = {
    "advertise": "clientPublish",
    "unadvertise": "clientPublish",
    "getParameters": "parameters",
    "setParameters": "parameters",
    "subscribeParameterUpdates": "parametersSubscribe",
    "unsubscribeParameterUpdates": "parametersSubscribe",
    "subscribeConnectionGraph": "connectionGraph",
    "unsubscribeConnectionGraph": "connectionGraph",
    "fetchAsset": "assets",
}
CAPABILITY_OF_BINARY_OPCODE = {1: "clientPublish", 2: "services"}

MESSAGE_DATA_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, receive time (ns)


class StatusLevel(IntEnum):
    INFO = 0
    WARNING = 1
    ERROR = 2


class ServerOpcode(IntEnum):
    MESSAGE_DATA = 0x01
    TIME = 0x02


@dataclass(frozen=True)
class Channel:
    """A topic as advertised to clients."""

    id: int
    topic: str
    schema_name: str       # e.g. "sensor_msgs/msg/JointState"
    schema: str            # ros2msg definition text (fault_monitor.ros.msg_types.message_definition)

    def advertisement(self) -> dict:
        return {"id": self.id, "topic": self.topic, "encoding": MESSAGE_ENCODING, "schemaName": self.schema_name,
                "schema": self.schema, "schemaEncoding": SCHEMA_ENCODING}


def server_info(name: str, session_id: str) -> str:
    return json.dumps({"op": "serverInfo", "name": name, "capabilities": [], "metadata": {},
                       "sessionId": session_id})


def advertise(channels: Iterable[Channel]) -> str:
    return json.dumps({"op": "advertise", "channels": [c.advertisement() for c in channels]})


def unadvertise(channel_ids: Iterable[int]) -> str:
    return json.dumps({"op": "unadvertise", "channelIds": list(channel_ids)})


def status(level: StatusLevel, message: str) -> str:
    return json.dumps({"op": "status", "level": int(level), "message": message})


def message_data(subscription_id: int, receive_time_ns: int, payload: bytes) -> bytes:
    """Binary Message Data frame: opcode 0x01, uint32 subscription id, uint64 time, payload."""
    return MESSAGE_DATA_HEADER.pack(ServerOpcode.MESSAGE_DATA, subscription_id, receive_time_ns) + payload


def parse_message_data(frame: bytes) -> tuple[int, int, bytes]:
    """Inverse of message_data (for clients and tests): (subscription id, time ns, payload)."""
    if len(frame) < MESSAGE_DATA_HEADER.size or frame[0] != ServerOpcode.MESSAGE_DATA:
        raise ValueError("not a Message Data frame")
    _, subscription_id, time_ns = MESSAGE_DATA_HEADER.unpack_from(frame)
    return subscription_id, time_ns, frame[MESSAGE_DATA_HEADER.size:]


@dataclass
class Outcome:
    """What handling one client message produced."""

    replies: list[str] = field(default_factory=list)      # JSON texts to send back
    subscribed: list[int] = field(default_factory=list)   # channel ids newly followed
    unsubscribed: list[int] = field(default_factory=list)  # channel ids no longer followed
    problems: list[str] = field(default_factory=list)     # what was wrong, for the log

    def reject(self, level: StatusLevel, text: str) -> "Outcome":
        self.problems.append(text)
        self.replies.append(status(level, text))
        return self


def _is_uint32(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= UINT32_MAX


class ClientSession:
    """One client's view of the server: which subscription id follows which channel.

    `channel_known(id)` tells whether a channel id is currently advertised; the session
    asks it rather than holding its own copy, so a channel removed on the server side is
    refused from then on.
    """

    def __init__(self, channel_known: Callable[[int], bool]) -> None:
        self._channel_known = channel_known
        self.subscriptions: dict[int, int] = {}          # subscription id -> channel id
        self._subscription_of: dict[int, int] = {}       # channel id -> subscription id
        self.problem_count = 0

    def subscription_for(self, channel_id: int) -> int | None:
        return self._subscription_of.get(channel_id)

    @property
    def channels(self) -> set[int]:
        return set(self._subscription_of)

    # -- client messages ----------------------------------------------------------------
    def handle_text(self, text: str) -> Outcome:
        try:
            message = json.loads(text)
        except (ValueError, RecursionError):
            return self._counted(Outcome().reject(StatusLevel.ERROR, "message is not JSON; expected an object "
                                                  "with an 'op' field (see the foxglove.websocket.v1 spec)"))
        if not isinstance(message, dict) or not isinstance(message.get("op"), str):
            return self._counted(Outcome().reject(StatusLevel.ERROR, "message is not a JSON object with a string "
                                                  "'op' field"))
        op = message["op"]
        if op == "subscribe":
            return self._counted(self._subscribe(message.get("subscriptions")))
        if op == "unsubscribe":
            return self._counted(self._unsubscribe(message.get("subscriptionIds")))
        if op in CAPABILITY_OF_OP:
            return self._counted(Outcome().reject(
                StatusLevel.ERROR, f"op {op!r} needs the {CAPABILITY_OF_OP[op]!r} capability, which this server "
                "does not offer (it only streams topics)"))
        return self._counted(Outcome().reject(StatusLevel.ERROR, f"unknown op {op[:64]!r}"))

    def handle_binary(self, data: bytes) -> Outcome:
        if not data:
            return self._counted(Outcome().reject(StatusLevel.ERROR, "empty binary message"))
        capability = CAPABILITY_OF_BINARY_OPCODE.get(data[0])
        if capability is not None:
            text = f"binary opcode 0x{data[0]:02x} needs the {capability!r} capability, which this server does " \
                   "not offer"
        else:
            text = f"unknown binary opcode 0x{data[0]:02x}"
        return self._counted(Outcome().reject(StatusLevel.ERROR, text))

    def drop_channel(self, channel_id: int) -> None:
        """Forget subscriptions to a channel the server stopped advertising."""
        subscription_id = self._subscription_of.pop(channel_id, None)
        if subscription_id is not None:
            del self.subscriptions[subscription_id]

    def close(self) -> list[int]:
        """End the session (the client left); returns the channels it followed."""
        channels = list(self._subscription_of)
        self.subscriptions.clear()
        self._subscription_of.clear()
        return channels

    # -- helpers ------------------------------------------------------------------------
    def _counted(self, outcome: Outcome) -> Outcome:
        self.problem_count += len(outcome.problems)
        return outcome

    def _subscribe(self, entries: object) -> Outcome:
        outcome = Outcome()
        if not isinstance(entries, list):
            return outcome.reject(StatusLevel.ERROR, "subscribe: 'subscriptions' must be a list of "
                                  "{id, channelId} objects")
        for n, entry in enumerate(entries):
            if not isinstance(entry, dict) or not _is_uint32(entry.get("id")) \
                    or not _is_uint32(entry.get("channelId")):
                outcome.reject(StatusLevel.ERROR, f"subscribe: subscriptions[{n}] must be {{id, channelId}} with "
                               "unsigned 32-bit integers")
                continue
            subscription_id, channel_id = entry["id"], entry["channelId"]
            if not self._channel_known(channel_id):
                outcome.reject(StatusLevel.ERROR, f"subscribe: channel {channel_id} is not advertised")
            elif subscription_id in self.subscriptions:
                outcome.reject(StatusLevel.ERROR, f"subscribe: subscription id {subscription_id} is already in use")
            elif channel_id in self._subscription_of:
                outcome.reject(StatusLevel.ERROR, f"subscribe: channel {channel_id} is already subscribed (as "
                               f"{self._subscription_of[channel_id]}); one subscription per channel")
            else:
                self.subscriptions[subscription_id] = channel_id
                self._subscription_of[channel_id] = subscription_id
                outcome.subscribed.append(channel_id)
        return outcome

    def _unsubscribe(self, ids: object) -> Outcome:
        outcome = Outcome()
        if not isinstance(ids, list):
            return outcome.reject(StatusLevel.ERROR, "unsubscribe: 'subscriptionIds' must be a list of numbers")
        for subscription_id in ids:
            channel_id = self.subscriptions.pop(subscription_id, None) if _is_uint32(subscription_id) else None
            if channel_id is None:
                outcome.reject(StatusLevel.WARNING, f"unsubscribe: no subscription {str(subscription_id)[:32]}")
                continue
            del self._subscription_of[channel_id]
            outcome.unsubscribed.append(channel_id)
        return outcome
