"""dashboard_bridge between real processes: sim_joint (a fault injected) -> monitor -> bridge -> Foxglove clients.

The clients are real WebSocket clients speaking the Foxglove protocol: foxglove.websocket.v1
(as Lichtblick does) and foxglove.sdk.v1 (as current Foxglove does). Payloads are decoded
with rclpy into the stock message types. Bad clients (garbage, abrupt disconnects,
unknown channels, not even HTTP) are each logged and leave the others streaming.
"""

import asyncio
import json
import re
import socket
import subprocess
import time

import pytest
import websockets
from rclpy.serialization import deserialize_message

from conftest import STARTUP_S, Processes, executable, wait_for
from dashboard_wire import exchange, get_request, status_code, upgrade_request
from model_fixtures import monitor_model

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fault_monitor.dashboards.foxglove_client import FoxgloveClient
from fault_monitor.dashboards.foxglove_protocol import SUBPROTOCOL_SDK, SUBPROTOCOL_V1
from fault_monitor.dashboards.streams import DEFAULT_TOPICS, KNOWN_TYPES, header_stamp_ns
from fault_monitor.ros.fault_label import FAULT_LABEL_KEYS, labels_by_joint, status_values
from fault_monitor.ros.msg_types import message_definition
from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id
from sim_joint.robot import JOINT_NAMES

FAULTED_JOINT, INJECTED = "wrist1_joint", "F6"
PORT_LINE = re.compile(r"Foxglove WebSocket on ws://127\.0\.0\.1:(\d+)")


def start_bridge(procs: Processes, env: dict, *params: str):
    args = [executable("dashboard_bridge"), "--ros-args", "-p", "port:=0"]
    for p in params:
        args += ["-p", p]
    proc = procs.start(args, env, "dashboard_bridge")
    assert wait_for(lambda: PORT_LINE.search(Processes.output(proc)) or proc.poll() is not None, STARTUP_S), \
        Processes.output(proc)
    match = PORT_LINE.search(Processes.output(proc))
    assert match, f"bridge did not start:\n{Processes.output(proc)}"
    return proc, f"ws://127.0.0.1:{match.group(1)}"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """sim_joint with wrist1_joint faulted (F6) from the start, the monitor, and a bridge; one ROS domain."""
    tmp = tmp_path_factory.mktemp("bridge")
    domain = claim_domain_id()
    env = localhost_env(domain)
    procs = Processes(tmp)
    try:
        procs.start([executable("sim_joint"), "--ros-args", "-p", f"fault.{FAULTED_JOINT}:={INJECTED}"], env,
                    "sim_joint")
        procs.start([executable("monitor"), "--ros-args", "-p", f"model_path:={monitor_model(tmp)}"], env, "monitor")
        bridge, url = start_bridge(procs, env)
        yield {"url": url, "bridge": bridge, "procs": procs, "env": env}
    finally:
        procs.stop_all()
        release_domain_id(domain)


def run(coroutine):
    return asyncio.run(asyncio.wait_for(coroutine, 120))


async def first_decoded(client: FoxgloveClient, topic: str, msg_type, accept=lambda m: True, timeout=60.0):
    deadline = time.monotonic() + timeout
    while True:
        receive_ns, payload = await client.next_message_on(topic, max(0.1, deadline - time.monotonic()))
        msg = deserialize_message(payload, msg_type)
        if accept(msg):
            return receive_ns, msg


def test_v1_client_sees_every_topic_and_decodes_fault_label_and_truth(stack):
    async def scenario():
        async with FoxgloveClient.connect(stack["url"], SUBPROTOCOL_V1) as client:
            assert client.ws.subprotocol == SUBPROTOCOL_V1
            channels = await client.wait_for_channels(DEFAULT_TOPICS)
            assert client.server_info["op"] == "serverInfo" and client.server_info["capabilities"] == []
            for topic, channel_id in channels.items():
                advertised = client.channels[channel_id]
                assert advertised["encoding"] == "cdr" and advertised["schemaEncoding"] == "ros2msg"
                assert advertised["schemaName"] == KNOWN_TYPES[topic]
                assert advertised["schema"] == message_definition(KNOWN_TYPES[topic])
            await client.subscribe(["/fault_label", "/fault_truth"])
            receive_ns, label = await first_decoded(client, "/fault_label", DiagnosticArray,
                                                    lambda m: status_values(m.status[0]).get("raw_label"))
            _, truth = await first_decoded(client, "/fault_truth", DiagnosticArray)
            return receive_ns, label, truth

    receive_ns, label, truth = run(scenario())
    assert abs(receive_ns - time.time_ns()) < 60e9  # the bridge stamps messages with their arrival time
    assert [s.name for s in label.status] == list(JOINT_NAMES)
    assert all(tuple(status_values(s)) == FAULT_LABEL_KEYS for s in label.status)
    assert labels_by_joint(truth)[FAULTED_JOINT].code == INJECTED  # the fault the test injected


def test_sdk_v1_clients_are_served_by_foxglove_sdk_on_the_same_port(stack):
    async def scenario():
        async with FoxgloveClient.connect(stack["url"], SUBPROTOCOL_SDK) as client:
            await client.subscribe(["/fault_label", "/joint_states"])
            _, label = await first_decoded(client, "/fault_label", DiagnosticArray)
            _, state = await first_decoded(client, "/joint_states", JointState)
            return client.ws.subprotocol, client.server_info, label, state

    subprotocol, info, label, state = run(scenario())
    assert subprotocol == SUBPROTOCOL_SDK
    assert info["metadata"]["fg-library"].startswith("foxglove-sdk")
    assert [s.name for s in label.status] == list(JOINT_NAMES)
    assert list(state.name) == list(JOINT_NAMES) and len(state.effort) == 6


def test_unsupported_subprotocols_and_plain_http_are_refused_with_a_reason(stack):
    async def scenario():
        with pytest.raises(websockets.InvalidStatus) as refused:
            await websockets.connect(stack["url"], subprotocols=["json"])
        return refused.value.response

    response = run(scenario())
    assert response.status_code == 400 and b"foxglove.websocket.v1" in response.body
    port = int(stack["url"].rsplit(":", 1)[1])
    plain = exchange(port, get_request(port))
    assert status_code(plain) == 426  # a browser pointed at it learns it needs WebSocket
    # the first refusal is logged at once (later ones in a summary line, at most one per 30 s)
    assert wait_for(lambda: "handshake refused (400" in Processes.output(stack["bridge"]), 5)


def delivered_fraction(messages: list[tuple[str, int, bytes]], topic: str) -> float:
    """Share of the 1 kHz samples between the first and last stamp received that arrived."""
    stamps = sorted({header_stamp_ns(payload) for t, _, payload in messages if t == topic})
    if len(stamps) < 2:
        return 0.0
    return len(stamps) / ((stamps[-1] - stamps[0]) // 1_000_000 + 1)


async def misbehave(url: str, port: int) -> None:
    """Every kind of bad client, one after the other."""
    # 1. garbage, unknown ops, a channel id nobody advertised, client publishing
    async with FoxgloveClient.connect(url) as rude:
        await rude.wait_for_channels(["/fault_label"])
        for text in ("{not json", '{"op": "dance"}',
                     json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99999}]}),
                     json.dumps({"op": "advertise", "channels": [{"id": 1, "topic": "/cmd"}]})):
            await rude.send_raw(text)
        await rude.send_raw(b"\xff\x00garbage")
        for expected in ("not JSON", "unknown op 'dance'", "channel 99999 is not advertised",
                         "'clientPublish' capability", "unknown binary opcode 0xff"):
            await rude.wait_for_status(expected)

    # 2. a subscriber that vanishes mid-stream: no close handshake, the TCP connection just dies
    vanishing = await FoxgloveClient.connect(url)
    await vanishing.subscribe(["/joint_states", "/joint_commands"])
    await vanishing.next_message_on("/joint_states", 30)
    vanishing.ws.transport.abort()

    # 3. not even HTTP, a page that re-pointed its own name at 127.0.0.1, a page of another site
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(b"\x16\x03\x01\x02\x00garbage that is no HTTP request\r\n\r\n")
    await writer.drain()
    assert (await asyncio.wait_for(reader.read(), 10)).startswith(b"HTTP/1.1 400")  # then closed
    writer.close()
    for request in (upgrade_request(port, host=f"evil.example:{port}"),
                    upgrade_request(port, origin="https://evil.example")):
        assert status_code(await asyncio.to_thread(exchange, port, request)) == 403


async def bridge_status(client: FoxgloveClient, accept, timeout: float = 10.0) -> dict[str, str]:
    """Return the bridge's own status on /diagnostics, once `accept(values)` holds."""
    await client.subscribe(["/diagnostics"])
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        _, diagnostics = await first_decoded(client, "/diagnostics", DiagnosticArray)
        mine = [s for s in diagnostics.status if s.name == "dashboard_bridge: clients"]
        if mine and accept(status_values(mine[0])):
            return status_values(mine[0])
    raise AssertionError("no dashboard_bridge status on /diagnostics that fits")


def test_bad_clients_are_logged_and_the_others_keep_streaming(stack):
    port = int(stack["url"].rsplit(":", 1)[1])

    async def delivered_over(client: FoxgloveClient, seconds: float) -> float:
        client.drain()
        await asyncio.sleep(seconds)
        return delivered_fraction(client.drain(), "/joint_states")

    async def scenario():
        async with FoxgloveClient.connect(stack["url"]) as healthy:
            await healthy.subscribe(["/joint_states", "/fault_label"])
            await healthy.next_message_on("/joint_states", 30)
            before = await delivered_over(healthy, 2.0)
            await misbehave(stack["url"], port)
            after = await delivered_over(healthy, 2.0)
            # the bridge counts what it refused in its own status on /diagnostics
            values = await bridge_status(healthy, lambda v: int(v["problems"]) >= 5 and int(v["refused_origin"]) >= 1)
            return before, after, values

    before, after, counters = run(scenario())
    assert int(counters["clients_total"]) >= 3 and int(counters["clients"]) >= 1
    # refused connections by reason (the not-HTTP one and the earlier tests' 400 and 426 are "request")
    assert int(counters["refused_host"]) >= 1 and int(counters["refused_origin"]) >= 1
    assert int(counters["refused_request"]) >= 1 and int(counters["refused_capacity"]) == 0
    # the healthy client did not notice: (nearly) every 1 kHz sample of the period reached it
    # (relative to before: on a starved machine the bridge itself falls behind)
    assert before > 0.1 and after > 0.5 * before, (before, after)
    assert stack["bridge"].poll() is None, Processes.output(stack["bridge"])
    log = Processes.output(stack["bridge"])
    for expected in ("not JSON", "unknown op 'dance'", "channel 99999 is not advertised",
                     "unknown binary opcode 0xff"):  # what a connected client did wrong is logged (a few per client)
        assert expected in log, f"{expected!r} not logged"
    assert "Traceback" not in log


def test_decimation_thins_joint_streams_alike_and_never_touches_labels(stack):
    _, thinned_url = start_bridge(stack["procs"], stack["env"], "decimate_hz:=100.0")

    async def stamps(url: str, seconds: float, both_ready: asyncio.Barrier) -> dict[str, list[int]]:
        async with FoxgloveClient.connect(url) as client:
            await client.subscribe(["/joint_states", "/joint_commands", "/fault_label"])
            await client.next_message_on("/joint_states", 30)
            await client.next_message_on("/fault_label", 60)
            # both clients count over the same seconds: on a loaded machine one could be labelled seconds after the
            # other, and two windows that did not overlap compared nothing (a failure seen with a bench beside it)
            await asyncio.wait_for(both_ready.wait(), 60)
            client.drain()
            out: dict[str, list[int]] = {"/joint_states": [], "/joint_commands": [], "/fault_label": []}
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                topic, _, payload = await client.next_message(10)
                out[topic].append(header_stamp_ns(payload))
            return out

    async def both():
        ready = asyncio.Barrier(2)
        return await asyncio.gather(stamps(stack["url"], 4.0, ready), stamps(thinned_url, 4.0, ready))

    full, thinned = run(both())
    # over the thinned stream's own span (the full client's may be shorter: it can start later)
    span_s = (max(thinned["/joint_states"]) - min(thinned["/joint_states"])) / 1e9 + 0.01
    rate = len(thinned["/joint_states"]) / span_s
    # never more than one sample per 10 ms of sensor time; and close to that when the
    # machine keeps up (best-effort: a starved bridge drops, so the lower bound is loose)
    buckets = [stamp // 10_000_000 for stamp in thinned["/joint_states"]]
    assert len(set(buckets)) == len(buckets), "two /joint_states in one 10 ms bucket at decimate_hz 100"
    assert 10 <= rate <= 105, f"{rate:.0f} /joint_states per second of sensor time at decimate_hz 100"
    # the client without decimation gets samples closer than 10 ms (a count against the thinned one compared how
    # much each best-effort stream dropped: 1 000 against 291 in 4 s with four busy loops beside the test)
    full_buckets = [stamp // 10_000_000 for stamp in full["/joint_states"]]
    assert len(set(full_buckets)) < len(full_buckets), "the undecimated client got one /joint_states per 10 ms at most"
    # the same samples survive on both streams, so reference - sensor can still be formed
    common = set(thinned["/joint_states"]) & set(thinned["/joint_commands"])
    assert len(common) >= 0.5 * len(thinned["/joint_states"])   # best-effort: either stream may drop
    # every label that reached the full bridge in the overlap reached the thinned one too
    overlap = [s for s in full["/fault_label"] if min(thinned["/fault_label"]) <= s <= max(thinned["/fault_label"])]
    assert overlap and set(overlap) <= set(thinned["/fault_label"])


def test_help_needs_no_ros_and_bad_parameters_are_refused_with_the_reason(tmp_path):
    domain = claim_domain_id()
    try:
        env = localhost_env(domain)
        with socket.socket() as taken:
            taken.bind(("127.0.0.1", 0))
            taken.listen()
            port = taken.getsockname()[1]
            refusals = [
                (["dashboard_bridge", "-p", "decimate_topics:=['/fault_label']", "-p", "decimate_hz:=100.0"],
                 ("/fault_label is never decimated",)),
                (["dashboard_bridge", "-p", "decimate_hz:=-5.0"], ("decimate_hz", ">= 0")),
                (["dashboard_bridge", "-p", f"port:={port}"], (f"cannot listen on 127.0.0.1:{port}",)),
                (["dashboard_bridge", "-p", "max_connections:=0"], ("max_connections", "0")),
                (["dashboard_bridge", "-p", "allowed_origins:=[1, 2]"], ("allowed_origins",)),
                (["dashboard", "-p", f"model_info:={tmp_path / 'none.json'}"], ("none.json does not exist",)),
                (["dashboard", "-p", "fused_rate_hz:=0.0"], ("fused_rate_hz", "0.1")),
                (["dashboard", "-p", "allowed_hosts:=localhost"], ("allowed_hosts",)),
            ]
            # all at once: each is a process start, and they do not interfere
            helps = [subprocess.Popen([executable(name), "--help"], env={"PATH": "/usr/bin:/bin"}, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                     for name in ("dashboard_bridge", "dashboard")]
            refused = [subprocess.Popen([executable(name), "--ros-args", *params], env=env, text=True,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                       for (name, *params), _ in refusals]
            for proc in helps:
                out, _ = proc.communicate(timeout=90)
                assert proc.returncode == 0 and "ROS parameters:" in out and "port (default" in out
            for proc, ((name, *params), expected) in zip(refused, refusals):
                _, err = proc.communicate(timeout=90)
                assert proc.returncode == 2, (name, params, err)
                assert "refusing to start" in err and all(e in err for e in expected) and "Traceback" not in err, err
    finally:
        release_domain_id(domain)


def test_a_client_that_stops_reading_loses_messages_alone(stack):
    # the kernel buffers up to 4 MiB for it first (tcp_wmem), then the bridge's own 50 KiB
    bridge, url = start_bridge(stack["procs"], stack["env"], "max_client_buffer_mb:=0.05")
    port = int(url.rsplit(":", 1)[1])

    async def scenario():
        async with FoxgloveClient.connect(url) as healthy:
            await healthy.subscribe(["/joint_states", "/joint_commands"])
            await healthy.next_message_on("/joint_states", 30)
            # a client with a tiny receive buffer that never reads after subscribing
            stuck_socket = socket.socket()
            stuck_socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            stuck_socket.connect(("127.0.0.1", port))
            stuck = await websockets.connect(url, sock=stuck_socket, subprotocols=[SUBPROTOCOL_V1], max_queue=1)
            channels = {}
            while len(channels) < 2:
                message = json.loads(await stuck.recv())
                channels |= {c["topic"]: c["id"] for c in message.get("channels", [])
                             if c["topic"] in ("/joint_states", "/joint_commands")}
            await stuck.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": cid} for i, cid in enumerate(channels.values())]}))
            healthy.drain()
            begin = time.monotonic()
            while "too slow, dropping" not in Processes.output(bridge) and time.monotonic() - begin < 30:
                await asyncio.sleep(0.5)
            await asyncio.sleep(3.0)  # and the healthy client goes on while the stuck one is dropped
            received = healthy.drain()
            stuck.transport.abort()
            return delivered_fraction(received, "/joint_states"), len(received)

    delivered, received = run(scenario())
    assert "too slow, dropping messages" in Processes.output(bridge), Processes.output(bridge)
    # the healthy client shares the small buffer limit yet keeps streaming
    assert received > 500 and delivered > 0.1, f"healthy client got {delivered:.0%} of /joint_states"
