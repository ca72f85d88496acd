"""FoxgloveServer on its own (no ROS): both subprotocols, demand, fan-out, framing edge cases."""

import asyncio
import json
import socket

import pytest
import websockets

from dashboard_wire import recorded_logger, wait_until

from fault_monitor.dashboards.foxglove_client import FoxgloveClient
from fault_monitor.dashboards.foxglove_server import FoxgloveServer
from fault_monitor.dashboards.foxglove_v1 import MAX_CLIENT_MESSAGE
from fault_monitor.dashboards.foxglove_protocol import SUBPROTOCOL_SDK, SUBPROTOCOL_V1, parse_message_data
from fault_monitor.ros.msg_types import message_definition

SCHEMA = "sensor_msgs/msg/JointState"


@pytest.fixture
def server():
    log, recorded = recorded_logger("test_dashboard_server")
    srv = FoxgloveServer("test", 0, log)
    srv.start()
    srv.recorded = recorded
    yield srv
    srv.stop()


def test_both_subprotocols_get_the_same_channels_and_bytes_and_demand_follows(server):
    channel = server.add_channel("/joint_states", SCHEMA, message_definition(SCHEMA))
    url = f"ws://127.0.0.1:{server.port}"

    async def scenario():
        async with FoxgloveClient.connect(url, SUBPROTOCOL_V1) as v1, \
                FoxgloveClient.connect(url, SUBPROTOCOL_SDK) as sdk:
            await v1.subscribe(["/joint_states"])
            await sdk.subscribe(["/joint_states"])
            assert await asyncio.to_thread(wait_until, lambda: server.demand().get("/joint_states") == 2)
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
            assert await asyncio.to_thread(wait_until, lambda: server.demand().get("/a") == 1)
            server.remove_channel(first)
            server.add_channel("/b", SCHEMA, message_definition(SCHEMA))
            await client.wait_for_channels(["/b"])
            assert await asyncio.to_thread(wait_until, lambda: client.channel_id("/a") is None)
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
            assert await asyncio.to_thread(wait_until, lambda: server.demand().get("/a") == 1)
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


def test_clients_numbering_subscriptions_differently_each_get_their_own_ids(server):
    channel = server.add_channel("/joint_states", SCHEMA, message_definition(SCHEMA))
    url = f"ws://127.0.0.1:{server.port}"

    async def scenario():
        async with FoxgloveClient.connect(url) as a, FoxgloveClient.connect(url) as b, \
                FoxgloveClient.connect(url) as c:
            await a.subscribe(["/joint_states"])     # subscription id 0
            b._next_subscription = 7
            await b.subscribe(["/joint_states"])     # 7
            await c.subscribe(["/joint_states"])     # 0, like a: framed once for both
            assert await asyncio.to_thread(wait_until, lambda: server.demand().get("/joint_states") == 3)
            groups = len(server._groups)
            for k in range(10):
                server.publish(channel, 5_000 + k, b"\x00\x01\x00\x00" + bytes([k]) * 4)
            # a client maps the subscription id of each frame back to its topic: a frame with another
            # client's id would not count as /joint_states here
            return groups, [[await client.next_message_on("/joint_states", 5) for _ in range(10)]
                            for client in (a, b, c)]

    groups, (a, b, c) = asyncio.run(scenario())
    assert groups == 2
    assert a == b == c == [(5_000 + k, b"\x00\x01\x00\x00" + bytes([k]) * 4) for k in range(10)]


def test_a_client_that_falls_behind_keeps_only_the_newest_message_of_each_topic():
    log, _ = recorded_logger("test_dashboard_server.slow")
    server = FoxgloveServer("test", 0, log, serve_sdk=False, max_client_buffer=64 << 10)
    server.start()
    try:
        telemetry = server.add_channel("/joint_states", SCHEMA, message_definition(SCHEMA))
        labels = server.add_channel("/fault_label", SCHEMA, message_definition(SCHEMA))
        pending = [(k, b"\x00\x01\x00\x00" + k.to_bytes(4, "little") + bytes(2048)) for k in range(6000)]

        def telemetry_source():   # 6000 messages of 2 KiB in batches of 200, far more than the kernel buffers
            batch, pending[:] = pending[:200], pending[200:]
            return batch

        async def scenario():
            sock = socket.socket()
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            sock.connect(("127.0.0.1", server.port))
            async with FoxgloveClient.connect(f"ws://127.0.0.1:{server.port}", sock=sock, max_queue=1) as slow:
                ids = await slow.subscribe(["/joint_states", "/fault_label"])
                assert await asyncio.to_thread(wait_until, lambda: server.demand().get("/fault_label") == 1)
                server.publish(labels, 1, b"\x00\x01\x00\x00F6")
                slow._reader.cancel()                 # stop reading: the socket fills up
                server.attach_source(telemetry, telemetry_source)
                assert await asyncio.to_thread(wait_until, lambda: not pending, 60)
                server.publish(labels, 2, b"\x00\x01\x00\x00F7")   # a label change while it is behind
                assert await asyncio.to_thread(wait_until, lambda: server.stats.dropped > 0, 60)
                got = []
                while True:                            # read again: everything it still gets
                    try:
                        frame = await asyncio.wait_for(slow.ws.recv(), 3)
                    except asyncio.TimeoutError:
                        break
                    if isinstance(frame, bytes):
                        got.append(parse_message_data(frame))
                return ids, got

        ids, got = asyncio.run(scenario())
        last_telemetry = [t for s, t, _ in got if s == ids["/joint_states"]][-1]
        assert last_telemetry == 5999                  # the newest telemetry arrives after the gap
        assert [p for s, _, p in got if s == ids["/fault_label"]][-1] == b"\x00\x01\x00\x00F7"   # and the label
        assert server.stats.dropped > 0 and server.stats.sent + server.stats.dropped <= 6002
        assert len(got) < 6002                         # it did not get every message: no unbounded queue
    finally:
        server.stop()


def test_a_source_that_fails_is_counted_every_time_and_logged_once(server):
    channel = server.add_channel("/joint_states", SCHEMA, message_definition(SCHEMA))

    def broken():
        raise ValueError("truncated CDR")

    server.attach_source(channel, broken)
    assert wait_until(lambda: server.counters()["forwarding_errors"] >= 20)   # every 20 ms, and the ticks go on
    server.detach_source(channel)
    failures = [line for line in server.recorded.lines if "truncated CDR" in line]
    assert len(failures) == 1 and "forwarding_errors" in failures[0]
