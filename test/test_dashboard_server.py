"""FoxgloveServer on its own (no ROS): both subprotocols, demand, fan-out, framing edge cases."""

import asyncio
import json
import logging
import time

import pytest
import websockets

from fault_monitor.dashboards.foxglove_client import FoxgloveClient
from fault_monitor.dashboards.foxglove_server import MAX_CLIENT_MESSAGE, FoxgloveServer
from fault_monitor.dashboards.foxglove_protocol import SUBPROTOCOL_SDK, SUBPROTOCOL_V1
from fault_monitor.ros.msg_types import message_definition

SCHEMA = "sensor_msgs/msg/JointState"


class Recorded(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


@pytest.fixture
def server():
    log = logging.getLogger(f"test_dashboard_server.{time.monotonic_ns()}")
    log.propagate = False
    recorded = Recorded()
    log.addHandler(recorded)
    srv = FoxgloveServer("test", 0, log)
    srv.start()
    srv.recorded = recorded
    yield srv
    srv.stop()


def wait_until(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_both_subprotocols_get_the_same_channels_and_bytes_and_demand_follows(server):
    channel = server.add_channel("/joint_states", SCHEMA, message_definition(SCHEMA))
    url = f"ws://127.0.0.1:{server.port}"

    async def scenario():
        async with FoxgloveClient.connect(url, SUBPROTOCOL_V1) as v1, FoxgloveClient.connect(url, SUBPROTOCOL_SDK) as sdk:
            await v1.subscribe(["/joint_states"])
            await sdk.subscribe(["/joint_states"])
            await asyncio.to_thread(wait_until, lambda: server.demand().get("/joint_states") == 2)
            for k in range(20):
                server.publish(channel, 1_000 + k, b"\x00\x01\x00\x00" + bytes([k]) * 8)
            got = [[await client.next_message_on("/joint_states", 5) for _ in range(20)] for client in (v1, sdk)]
            return got, v1.ws.subprotocol, sdk.ws.subprotocol

    got, v1_name, sdk_name = asyncio.run(scenario())
    assert (v1_name, sdk_name) == (SUBPROTOCOL_V1, SUBPROTOCOL_SDK)
    expected = [(1_000 + k, b"\x00\x01\x00\x00" + bytes([k]) * 8) for k in range(20)]
    assert got[0] == expected and got[1] == expected  # same bytes, same order, same receive times
    assert wait_until(lambda: server.demand() == {})  # both gone: the bridge may drop its ROS subscription
    assert server.stats.clients_total == 2 and server.stats.sent >= 20


def test_removed_channels_are_unadvertised_and_new_ones_advertised_live(server):
    first = server.add_channel("/a", SCHEMA, message_definition(SCHEMA))

    async def scenario():
        async with FoxgloveClient.connect(f"ws://127.0.0.1:{server.port}") as client:
            await client.subscribe(["/a"])
            await asyncio.to_thread(wait_until, lambda: server.demand().get("/a") == 1)
            server.remove_channel(first)
            server.add_channel("/b", SCHEMA, message_definition(SCHEMA))
            await client.wait_for_channels(["/b"])
            await asyncio.to_thread(wait_until, lambda: client.channel_id("/a") is None)
            return client.channel_id("/a")

    assert asyncio.run(scenario()) is None
    assert server.demand() == {}


def test_fragmented_pings_and_oversized_messages(server):
    server.add_channel("/a", SCHEMA, message_definition(SCHEMA))
    url = f"ws://127.0.0.1:{server.port}"

    async def scenario():
        async with FoxgloveClient.connect(url) as client:
            await client.wait_for_channels(["/a"])
            # a subscribe split over three frames is one message
            text = json.dumps({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": client.channel_id("/a")}]})
            await client.ws.send([text[:5], text[5:20], text[20:]])
            await asyncio.to_thread(wait_until, lambda: server.demand().get("/a") == 1)
            pong = await client.ws.ping()
            await asyncio.wait_for(pong, 5)
        async with websockets.connect(url, subprotocols=[SUBPROTOCOL_V1], max_size=None) as big:
            await big.send("x" * (MAX_CLIENT_MESSAGE + 10))
            with pytest.raises(websockets.ConnectionClosed) as closed:
                while True:
                    await asyncio.wait_for(big.recv(), 5)
            return closed.value.rcvd.code if closed.value.rcvd else None

    assert asyncio.run(scenario()) == 1009  # "message too big", and the server lives on
    assert any("WebSocket protocol error" in line or "over" in line for line in server.recorded.lines)
    assert wait_until(lambda: server.stats.clients == 0)
