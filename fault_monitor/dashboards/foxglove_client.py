"""A minimal Foxglove WebSocket client (asyncio), for the tests, the bench and debugging.

    async with FoxgloveClient.connect("ws://127.0.0.1:8765") as client:
        await client.subscribe(["/fault_label"])
        topic, receive_ns, cdr = await client.next_message()

It speaks foxglove.websocket.v1 by default, as Lichtblick does; `subprotocol` picks
foxglove.sdk.v1 instead. Payloads are returned as received (CDR for this bridge).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterable

import websockets

from fault_monitor.dashboards.foxglove_protocol import SUBPROTOCOL_V1, parse_message_data


class FoxgloveClient:
    def __init__(self, ws) -> None:
        self.ws = ws
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}          # channel id -> advertisement
        self.statuses: list[dict] = []               # status messages received
        self.subscriptions: dict[int, int] = {}      # subscription id -> channel id
        self._next_subscription = 0
        self._messages: asyncio.Queue[tuple[str, int, bytes]] = asyncio.Queue()
        self._reader = asyncio.create_task(self._read())

    @classmethod
    def connect(cls, url: str, subprotocol: str = SUBPROTOCOL_V1, **kwargs) -> "_Connecting":
        return _Connecting(url, subprotocol, kwargs)

    async def _read(self) -> None:
        try:
            async for frame in self.ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame and frame[0] == 0x01:
                    subscription_id, receive_ns, payload = parse_message_data(frame)
                    channel = self.channels.get(self.subscriptions.get(subscription_id, -1), {})
                    await self._messages.put((channel.get("topic", "?"), receive_ns, payload))
        except websockets.ConnectionClosed:
            pass

    def _on_text(self, message: dict) -> None:
        op = message.get("op")
        if op == "serverInfo":
            self.server_info = message
        elif op == "advertise":
            self.channels.update({c["id"]: c for c in message["channels"]})
        elif op == "unadvertise":
            for channel_id in message["channelIds"]:
                self.channels.pop(channel_id, None)
        elif op == "status":
            self.statuses.append(message)

    def channel_id(self, topic: str) -> int | None:
        return next((cid for cid, c in self.channels.items() if c["topic"] == topic), None)

    async def wait_for_channels(self, topics: Iterable[str], timeout: float = 10.0) -> dict[str, int]:
        topics = list(topics)
        deadline = asyncio.get_running_loop().time() + timeout
        while any(self.channel_id(t) is None for t in topics):
            if asyncio.get_running_loop().time() > deadline:
                missing = [t for t in topics if self.channel_id(t) is None]
                raise TimeoutError(f"not advertised within {timeout} s: {missing}")
            await asyncio.sleep(0.02)
        return {t: self.channel_id(t) for t in topics}

    async def subscribe(self, topics: Iterable[str], timeout: float = 10.0) -> dict[str, int]:
        """Subscribe to topics once advertised; returns topic -> subscription id."""
        ids = await self.wait_for_channels(topics, timeout)
        subscriptions = []
        out = {}
        for topic, channel_id in ids.items():
            subscription_id = self._next_subscription
            self._next_subscription += 1
            self.subscriptions[subscription_id] = channel_id
            subscriptions.append({"id": subscription_id, "channelId": channel_id})
            out[topic] = subscription_id
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        return out

    async def send_raw(self, data: str | bytes) -> None:
        await self.ws.send(data)

    async def next_message(self, timeout: float = 10.0) -> tuple[str, int, bytes]:
        return await asyncio.wait_for(self._messages.get(), timeout)

    async def next_message_on(self, topic: str, timeout: float = 10.0) -> tuple[int, bytes]:
        deadline = asyncio.get_running_loop().time() + timeout
        while True:
            left = deadline - asyncio.get_running_loop().time()
            if left <= 0:
                raise TimeoutError(f"no message on {topic} within {timeout} s")
            got_topic, receive_ns, payload = await self.next_message(left)
            if got_topic == topic:
                return receive_ns, payload

    async def wait_for_status(self, contains: str, timeout: float = 5.0) -> dict:
        deadline = asyncio.get_running_loop().time() + timeout
        while True:
            for s in self.statuses:
                if contains in s.get("message", ""):
                    return s
            if asyncio.get_running_loop().time() > deadline:
                raise TimeoutError(f"no status containing {contains!r} within {timeout} s: {self.statuses}")
            await asyncio.sleep(0.02)

    def drain(self) -> list[tuple[str, int, bytes]]:
        """Take every queued message: (topic, receive time ns, CDR payload)."""
        out = []
        while not self._messages.empty():
            out.append(self._messages.get_nowait())
        return out

    async def close(self) -> None:
        await self.ws.close()
        self._reader.cancel()


class _Connecting:
    def __init__(self, url: str, subprotocol: str, kwargs: dict) -> None:
        self.url, self.subprotocol, self.kwargs = url, subprotocol, kwargs
        self.client: FoxgloveClient | None = None

    async def __aenter__(self) -> FoxgloveClient:
        ws = await websockets.connect(self.url, subprotocols=[self.subprotocol], max_size=None,
                                      compression=None, **self.kwargs)
        self.client = FoxgloveClient(ws)
        return self.client

    async def __aexit__(self, *exc) -> None:
        if self.client is not None:
            await self.client.close()

    def __await__(self):
        return self.__aenter__().__await__()
