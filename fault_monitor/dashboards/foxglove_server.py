"""The bridge's Foxglove WebSocket server: one port, both subprotocol names.

foxglove-sdk 0.30's server only completes handshakes that offer `foxglove.sdk.v1`
(rust/foxglove/src/websocket/handshake.rs answers anything else with HTTP 400, and the
name is not configurable), while Lichtblick and older Foxglove releases offer only
`foxglove.websocket.v1`. So a small router owns the public port and reads each client's
upgrade request:

  offers foxglove.sdk.v1          -> the bytes are spliced, untouched, to foxglove-sdk's
                                     own server on an internal 127.0.0.1 port;
  offers foxglove.websocket.v1    -> served here: websockets' sans-I/O protocol for the
                                     RFC 6455 framing, dashboard_protocol for the
                                     Foxglove messages;
  anything else                   -> a 400 that names the subprotocols to offer.

Messages reach the v1 clients through one flush per FLUSH_DELAY_S: the ROS thread
appends (channel, time, CDR) to an outbox and the loop writes each client's frames with a
single write, so ten clients on two 1 kHz topics cost a few hundred writes a second, not
twenty thousand. A client whose socket buffer passes `max_client_buffer` bytes is too
slow: its data messages are dropped (counted, and it is told once) until it drains;
control messages always go through.
"""

from __future__ import annotations

import asyncio
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass

from websockets.frames import Frame, Opcode
from websockets.protocol import State
from websockets.server import ServerProtocol

from fault_monitor.dashboards import foxglove_protocol as fp
from fault_monitor.dashboards.event_loop import Log, LoopThread

FLUSH_DELAY_S = 0.005
HANDSHAKE_TIMEOUT_S = 10.0
MAX_REQUEST_HEAD = 16 * 1024
MAX_CLIENT_MESSAGE = 1 << 20          # a Foxglove client sends small JSON; anything bigger is abuse
DEFAULT_CLIENT_BUFFER = 8 << 20
PROBLEMS_LOGGED_PER_CLIENT = 10       # then one line per 100, so garbage cannot flood the log
READ_CHUNK = 1 << 16


def binary_frame_header(length: int) -> bytes:
    """RFC 6455 header of an unmasked, unfragmented binary frame (server to client)."""
    if length < 126:
        return struct.pack("!BB", 0x82, length)
    if length < 1 << 16:
        return struct.pack("!BBH", 0x82, 126, length)
    return struct.pack("!BBQ", 0x82, 127, length)


@dataclass
class ServerStats:
    clients: int = 0              # connected now (both subprotocols)
    clients_total: int = 0        # ever connected
    sdk_clients: int = 0          # connected now through foxglove-sdk
    problems: int = 0             # bad client messages and failed handshakes
    dropped: int = 0              # data messages not sent to a slow client
    sent: int = 0                 # data messages sent to v1 clients


class _SdkSide:
    """foxglove-sdk's server on an internal port, for clients that speak foxglove.sdk.v1."""

    def __init__(self, name: str, log: Log) -> None:
        import foxglove

        self._foxglove = foxglove
        self._log = log
        self._lock = threading.Lock()
        self.subscribers: dict[str, int] = {}
        self.channels: dict[int, object] = {}
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self.context,
                                            server_listener=self)

    @property
    def port(self) -> int:
        return int(self.server.port)

    # ServerListener protocol (called from the SDK's threads)
    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self.subscribers[channel.topic] = self.subscribers.get(channel.topic, 0) + 1

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            self.subscribers[channel.topic] = max(0, self.subscribers.get(channel.topic, 0) - 1)

    def demand(self) -> dict[str, int]:
        with self._lock:
            return {t: n for t, n in self.subscribers.items() if n}

    def add(self, channel: fp.Channel) -> None:
        schema = self._foxglove.Schema(name=channel.schema_name, encoding=fp.SCHEMA_ENCODING,
                                       data=channel.schema.encode())
        self.channels[channel.id] = self._foxglove.Channel(channel.topic, message_encoding=fp.MESSAGE_ENCODING,
                                                           schema=schema, context=self.context)

    def remove(self, channel_id: int) -> None:
        sdk_channel = self.channels.pop(channel_id, None)
        if sdk_channel is not None:
            sdk_channel.close()

    def publish(self, channel_id: int, topic: str, receive_ns: int, payload: bytes) -> None:
        if self.subscribers.get(topic):
            sdk_channel = self.channels.get(channel_id)
            if sdk_channel is not None:
                sdk_channel.log(payload, log_time=receive_ns)

    def stop(self) -> None:
        self.server.stop()


class _V1Client:
    """One foxglove.websocket.v1 connection (runs on the server's loop)."""

    def __init__(self, server: "FoxgloveServer", protocol: ServerProtocol, reader: asyncio.StreamReader,
                 writer: asyncio.StreamWriter, peer: str) -> None:
        self.server = server
        self.protocol = protocol
        self.reader = reader
        self.writer = writer
        self.peer = peer
        self.session = fp.ClientSession(server.channel_known)
        self.advertised: set[int] = set()
        self.pending: list[bytes] = []      # frame headers and Message Data, alternating
        self.pending_messages = 0
        self.dropping = False
        self._fragments: list[bytes] = []
        self._fragment_opcode: Opcode | None = None

    @property
    def is_open(self) -> bool:
        return self.protocol.state is State.OPEN and not self.writer.is_closing()

    def write_protocol_output(self) -> None:
        for data in self.protocol.data_to_send():
            if data:
                self.writer.write(data)
            elif self.writer.can_write_eof():
                self.writer.write_eof()

    def send_text(self, text: str) -> None:
        if self.is_open:
            self.protocol.send_text(text.encode())
            self.write_protocol_output()

    def advertise(self, channels: list[fp.Channel]) -> None:
        fresh = [c for c in channels if c.id not in self.advertised]
        if fresh:
            self.advertised.update(c.id for c in fresh)
            self.send_text(fp.advertise(fresh))

    def flush_data(self) -> None:
        """Write the frames queued by the last flush in one go, unless the client is too slow."""
        frames, count, self.pending, self.pending_messages = self.pending, self.pending_messages, [], 0
        if not frames or not self.is_open:
            return
        if self.writer.transport.get_write_buffer_size() > self.server.max_client_buffer:
            self.server.stats.dropped += count
            if not self.dropping:
                self.dropping = True
                self.server.log.warning(f"foxglove client {self.peer}: too slow, dropping messages until it "
                                        "catches up")
                self.send_text(fp.status(fp.StatusLevel.WARNING, "server: you are not keeping up; messages are "
                                         "being dropped"))
            return
        self.dropping = False
        self.server.stats.sent += count
        self.writer.write(b"".join(frames))

    async def run(self) -> None:
        while True:
            try:
                data = await self.reader.read(READ_CHUNK)
            except (ConnectionError, OSError):
                data = b""
            if data:
                self.protocol.receive_data(data)
            else:
                self.protocol.receive_eof()
            for event in self.protocol.events_received():
                if isinstance(event, Frame):
                    self._on_frame(event)
            self.write_protocol_output()
            if not data or self.protocol.state is State.CLOSED:
                return
            if self.protocol.parser_exc is not None:  # protocol error: close frame is on its way
                self.server.note_problem(self, f"WebSocket protocol error: {self.protocol.parser_exc}")
                return

    def _on_frame(self, frame: Frame) -> None:
        if frame.opcode in (Opcode.TEXT, Opcode.BINARY):
            self._fragment_opcode, self._fragments = frame.opcode, [frame.data]
        elif frame.opcode is Opcode.CONT and self._fragment_opcode is not None:
            self._fragments.append(frame.data)
        else:
            return  # ping, pong, close: the sans-I/O protocol answers those itself
        if sum(len(f) for f in self._fragments) > MAX_CLIENT_MESSAGE:
            self.server.note_problem(self, f"message over {MAX_CLIENT_MESSAGE} bytes")
            self.protocol.fail(1009, "message too big")
            self._fragment_opcode, self._fragments = None, []
            return
        if not frame.fin:
            return
        data, opcode = b"".join(self._fragments), self._fragment_opcode
        self._fragment_opcode, self._fragments = None, []
        if opcode is Opcode.TEXT:
            try:
                outcome = self.session.handle_text(data.decode("utf-8"))
            except UnicodeDecodeError:
                outcome = fp.Outcome().reject(fp.StatusLevel.ERROR, "text message is not UTF-8")
                self.session.problem_count += 1
        else:
            outcome = self.session.handle_binary(data)
        self.server.apply(self, outcome)


class FoxgloveServer:
    """Serves channels to Foxglove clients; `add_channel`, `publish`, `demand` are thread-safe."""

    def __init__(self, name: str, port: int, log: Log, serve_sdk: bool = True,
                 max_client_buffer: int = DEFAULT_CLIENT_BUFFER) -> None:
        self.name = name
        self.requested_port = port
        self.log = log
        self.serve_sdk = serve_sdk
        self.max_client_buffer = max_client_buffer
        self.stats = ServerStats()
        self.session_id = str(time.time_ns())
        self._runtime = LoopThread("foxglove_server")
        self._server: asyncio.base_events.Server | None = None
        self._sdk: _SdkSide | None = None
        self._lock = threading.Lock()
        self._channels: dict[int, fp.Channel] = {}
        self._next_channel_id = 1
        self._clients: set[_V1Client] = set()
        self._subscribers: dict[int, list[tuple[_V1Client, int]]] = {}   # channel -> (client, subscription)
        self._v1_demand: dict[str, int] = {}
        self._outbox: deque[tuple[int, int, bytes]] = deque()
        self._flush_pending = False
        self.port = 0

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Bind 127.0.0.1:port (0: any free port; see .port). Raises OSError if it is taken."""
        if self.serve_sdk:
            try:
                self._sdk = _SdkSide(self.name, self.log)
            except Exception as exc:  # the v1 side serves sdk.v1 clients too: degrade, don't die
                self.log.warning(f"foxglove-sdk server failed to start ({type(exc).__name__}: {exc}); "
                                 "serving foxglove.sdk.v1 clients with the built-in implementation")
        self._runtime.start()
        try:
            self._server = self._runtime.run(lambda: asyncio.start_server(
                self._on_connection, "127.0.0.1", self.requested_port, limit=MAX_REQUEST_HEAD))
        except OSError:
            self.stop()
            raise
        self.port = int(self._server.sockets[0].getsockname()[1])

    def stop(self) -> None:
        if self._server is not None:
            async def shutdown() -> None:
                self._server.close()
                for client in list(self._clients):
                    if client.is_open:
                        client.protocol.send_close(1001, "server shutting down")
                        client.write_protocol_output()
                    client.writer.close()
                await asyncio.sleep(0.1)  # let the connections' tasks see their ends
            try:
                self._runtime.run(shutdown, timeout=5.0)
            except (RuntimeError, TimeoutError):
                pass
            self._server = None
        self._runtime.stop()
        if self._sdk is not None:
            self._sdk.stop()
            self._sdk = None

    # -- channels and data (any thread) --------------------------------------------------
    def add_channel(self, topic: str, schema_name: str, schema: str) -> int:
        with self._lock:
            channel = fp.Channel(self._next_channel_id, topic, schema_name, schema)
            self._next_channel_id += 1
            self._channels[channel.id] = channel
        if self._sdk is not None:
            self._sdk.add(channel)
        self._runtime.call(self._advertise_to_all, channel)
        return channel.id

    def remove_channel(self, channel_id: int) -> None:
        with self._lock:
            channel = self._channels.pop(channel_id, None)
        if channel is None:
            return
        if self._sdk is not None:
            self._sdk.remove(channel_id)
        self._runtime.call(self._unadvertise_to_all, channel)

    def channel_known(self, channel_id: int) -> bool:
        return channel_id in self._channels

    def publish(self, channel_id: int, receive_ns: int, payload: bytes) -> None:
        """Forward one CDR message; cheap when nobody follows the channel."""
        channel = self._channels.get(channel_id)
        if channel is None:
            return
        if self._sdk is not None:
            self._sdk.publish(channel_id, channel.topic, receive_ns, payload)
        if channel_id not in self._subscribers:
            return
        self._outbox.append((channel_id, receive_ns, payload))
        if not self._flush_pending:
            self._flush_pending = True
            self._runtime.call(self._arm_flush)

    def demand(self) -> dict[str, int]:
        """Subscribers per topic over both kinds of client."""
        with self._lock:
            demand = dict(self._v1_demand)
        if self._sdk is not None:
            for topic, n in self._sdk.demand().items():
                demand[topic] = demand.get(topic, 0) + n
        return {t: n for t, n in demand.items() if n}

    def sdk_clients(self) -> int:
        return self.stats.sdk_clients

    # -- loop side ----------------------------------------------------------------------
    def _arm_flush(self) -> None:
        self._runtime.loop.call_later(FLUSH_DELAY_S, self._flush)

    def _flush(self) -> None:
        self._flush_pending = False
        touched: set[_V1Client] = set()
        outbox = self._outbox
        while outbox:
            channel_id, receive_ns, payload = outbox.popleft()
            frames: dict[int, tuple[bytes, bytes]] = {}  # clients numbering alike share one frame
            for client, subscription_id in self._subscribers.get(channel_id, ()):
                frame = frames.get(subscription_id)
                if frame is None:
                    data = fp.message_data(subscription_id, receive_ns, payload)
                    frame = frames[subscription_id] = (binary_frame_header(len(data)), data)
                client.pending += frame
                client.pending_messages += 1
                touched.add(client)
        for client in touched:
            client.flush_data()

    def _advertise_to_all(self, channel: fp.Channel) -> None:
        for client in self._clients:
            client.advertise([channel])

    def _unadvertise_to_all(self, channel: fp.Channel) -> None:
        for client in self._clients:
            if channel.id in client.advertised:
                client.advertised.discard(channel.id)
                if client.session.subscription_for(channel.id) is not None:
                    client.session.drop_channel(channel.id)
                    self._demand_changed(channel.topic, -1)
                client.send_text(fp.unadvertise([channel.id]))
        self._rebuild_subscribers()

    def apply(self, client: _V1Client, outcome: fp.Outcome) -> None:
        for text in outcome.replies:
            client.send_text(text)
        for problem in outcome.problems:
            self.note_problem(client, problem)
        for channel_id in outcome.subscribed:
            self._demand_changed(self._topic(channel_id), +1)
            self.log.info(f"foxglove client {client.peer} subscribed to {self._topic(channel_id)}")
        for channel_id in outcome.unsubscribed:
            self._demand_changed(self._topic(channel_id), -1)
        if outcome.subscribed or outcome.unsubscribed:
            self._rebuild_subscribers()

    def note_problem(self, client: _V1Client, problem: str) -> None:
        self.stats.problems += 1
        n = client.session.problem_count
        if n <= PROBLEMS_LOGGED_PER_CLIENT or n % 100 == 0:
            suffix = f" ({n} problems from this client so far)" if n > PROBLEMS_LOGGED_PER_CLIENT else ""
            self.log.warning(f"foxglove client {client.peer}: {problem}{suffix}")

    def _topic(self, channel_id: int) -> str:
        channel = self._channels.get(channel_id)
        return channel.topic if channel else f"channel {channel_id}"

    def _demand_changed(self, topic: str, delta: int) -> None:
        with self._lock:
            self._v1_demand[topic] = max(0, self._v1_demand.get(topic, 0) + delta)

    def _rebuild_subscribers(self) -> None:
        subscribers: dict[int, list[tuple[_V1Client, int]]] = {}
        for client in self._clients:
            for subscription_id, channel_id in client.session.subscriptions.items():
                subscribers.setdefault(channel_id, []).append((client, subscription_id))
        self._subscribers = subscribers  # one assignment: publish() reads it from the ROS thread

    # -- connections --------------------------------------------------------------------
    async def _on_connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        host, port = (writer.get_extra_info("peername") or ("?", 0))[:2]
        peer = f"{host}:{port}"
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HANDSHAKE_TIMEOUT_S)
        except (asyncio.TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError,
                OSError) as exc:
            self.stats.problems += 1
            self.log.warning(f"foxglove client {peer}: no complete HTTP upgrade request ({type(exc).__name__})")
            writer.close()
            return
        try:
            if self._sdk is not None and fp.SUBPROTOCOL_SDK in fp.offered_subprotocols(head):
                await self._splice_to_sdk(head, reader, writer, peer)
            else:
                await self._serve_v1(head, reader, writer, peer)
        except Exception as exc:  # one client's failure must never take the server down
            self.stats.problems += 1
            self.log.error(f"foxglove client {peer}: connection failed: {type(exc).__name__}: {exc}")
        finally:
            writer.close()

    async def _serve_v1(self, head: bytes, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                        peer: str) -> None:
        protocol = ServerProtocol(subprotocols=[fp.SUBPROTOCOL_V1, fp.SUBPROTOCOL_SDK], max_size=MAX_CLIENT_MESSAGE)
        protocol.receive_data(head)
        requests = protocol.events_received()
        if not requests:
            self.stats.problems += 1
            self.log.warning(f"foxglove client {peer}: not an HTTP request")
            return
        response = protocol.accept(requests[0])
        protocol.send_response(response)
        for data in protocol.data_to_send():
            writer.write(data)
        if response.status_code != 101:
            self.stats.problems += 1
            reason = (response.body or b"").decode(errors="replace").strip().splitlines()
            self.log.warning(f"foxglove client {peer}: handshake refused ({response.status_code}: "
                             f"{reason[0] if reason else response.reason_phrase})")
            await writer.drain()
            return
        client = _V1Client(self, protocol, reader, writer, peer)
        self._clients.add(client)
        self.stats.clients += 1
        self.stats.clients_total += 1
        self.log.info(f"foxglove client {peer} connected ({protocol.subprotocol})")
        try:
            client.send_text(fp.server_info(self.name, self.session_id))
            with self._lock:
                channels = list(self._channels.values())
            client.advertise(channels)
            await client.run()
        finally:
            self._clients.discard(client)
            self.stats.clients -= 1
            for channel_id in client.session.close():
                self._demand_changed(self._topic(channel_id), -1)
            self._rebuild_subscribers()
            self.log.info(f"foxglove client {peer} disconnected")

    async def _splice_to_sdk(self, head: bytes, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                             peer: str) -> None:
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self._sdk.port)
        up_writer.write(head)
        self.stats.clients += 1
        self.stats.sdk_clients += 1
        self.stats.clients_total += 1
        self.log.info(f"foxglove client {peer} connected (foxglove.sdk.v1, served by foxglove-sdk)")
        pumps = [asyncio.create_task(_pump(reader, up_writer)), asyncio.create_task(_pump(up_reader, writer))]
        try:
            await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in pumps:
                task.cancel()
            up_writer.close()
            self.stats.clients -= 1
            self.stats.sdk_clients -= 1
            self.log.info(f"foxglove client {peer} disconnected")


async def _pump(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
    try:
        while data := await source.read(READ_CHUNK):
            sink.write(data)
            await sink.drain()
    except (ConnectionError, OSError):
        pass
