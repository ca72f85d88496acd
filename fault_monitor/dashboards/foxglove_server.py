"""The bridge's Foxglove WebSocket server: one port, both subprotocol names, every request checked first.

foxglove-sdk 0.30's server only completes handshakes that offer `foxglove.sdk.v1`
(rust/foxglove/src/websocket/handshake.rs answers anything else with HTTP 400, and the
name is not configurable), while Lichtblick and older Foxglove releases offer only
`foxglove.websocket.v1`. So a small router owns the public port, reads each client's
request and checks it (access.AccessPolicy: Host, Origin, max_connections; refusals are
counted and logged sparingly by incidents.IncidentLog), then:

  offers foxglove.sdk.v1          -> the bytes are spliced, untouched, to foxglove-sdk's
                                     own server on an internal TLS port (foxglove_sdk);
  offers foxglove.websocket.v1    -> served here (foxglove_v1: websockets' sans-I/O protocol
                                     for RFC 6455, foxglove_protocol for the messages);
  anything else                   -> a 400 that names the subprotocols to offer.

Data is pulled, not pushed: the bridge attaches a source per channel (streams.TopicSource),
and while any is attached the loop takes every source's new messages each PUMP_PERIOD_S,
logs them to foxglove-sdk's channels and frames them once per group of v1 clients that
number their subscriptions alike (fanout). Nothing runs per message in the ROS executor,
and ten clients on two 1 kHz topics cost a few hundred writes a second, not twenty thousand.
`publish` (any thread) adds single messages to the next batch.
"""

from __future__ import annotations

import asyncio
import http
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from operator import itemgetter

from fault_monitor.dashboards import foxglove_protocol as fp
from fault_monitor.dashboards.access import AccessPolicy, Refusal, RequestHead, refusal_response
from fault_monitor.dashboards.event_loop import Log, LoopThread, Periodic
from fault_monitor.dashboards.fanout import Batch, Group, deliver, group_clients
from fault_monitor.dashboards.foxglove_sdk import SdkSide
from fault_monitor.dashboards.foxglove_v1 import REFUSAL_DRAIN_S, V1Connection, serve_v1
from fault_monitor.dashboards.incidents import SUMMARY_PERIOD_S, ConnectionGate, IncidentLog

PUMP_PERIOD_S = 0.02                  # 50 batches a second, about as often as a viewer redraws
HANDSHAKE_TIMEOUT_S = 10.0
MAX_REQUEST_HEAD = 16 * 1024
DEFAULT_CLIENT_BUFFER = 8 << 20
PROBLEMS_LOGGED_PER_CLIENT = 10       # then one line per 100, so garbage cannot flood the log
Source = Callable[[], list[tuple[int, bytes]]]   # new messages: [(receive time ns, CDR)]
NOT_HTTP = Refusal(http.HTTPStatus.BAD_REQUEST, "request", "not an HTTP/1.1 request (this server speaks plain ws://, "
                   "no TLS)")


@dataclass
class ServerStats:
    clients: int = 0              # connected now (both subprotocols)
    clients_total: int = 0        # ever connected
    sdk_clients: int = 0          # connected now through foxglove-sdk
    problems: int = 0             # bad messages from connected clients
    dropped: int = 0              # data messages a slow client never got (a newer one of its topic did)
    sent: int = 0                 # data messages sent to v1 clients


class FoxgloveServer:
    """Serves channels to Foxglove clients; `add_channel`, `attach_source`, `publish`, `demand` are thread-safe."""

    def __init__(self, name: str, port: int, log: Log, serve_sdk: bool = True,
                 max_client_buffer: int = DEFAULT_CLIENT_BUFFER, policy: AccessPolicy | None = None,
                 handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S, incident_period_s: float = SUMMARY_PERIOD_S) -> None:
        self.name = name
        self.requested_port = port
        self.log = log
        self.serve_sdk = serve_sdk
        self.max_client_buffer = max_client_buffer
        self.policy = policy or AccessPolicy()
        self.handshake_timeout_s = handshake_timeout_s
        self.stats = ServerStats()
        self.session_id = str(time.time_ns())
        self._runtime = LoopThread("foxglove_server")
        self.incidents = IncidentLog(log, "Foxglove WebSocket", incident_period_s, self._runtime.loop.call_later)
        self._gate = ConnectionGate(self.policy.max_connections)
        self._server: asyncio.base_events.Server | None = None
        self._sdk: SdkSide | None = None
        self._lock = threading.Lock()
        self._channels: dict[int, fp.Channel] = {}
        self._next_channel_id = 1
        self._clients: set[V1Connection] = set()
        self._groups: list[Group] = []
        self._v1_demand: dict[str, int] = {}
        self._sources: dict[int, Source] = {}
        self._outbox: deque[tuple[int, int, bytes]] = deque()
        self._one_pump_armed = False
        self._pump = Periodic(self._runtime.loop, PUMP_PERIOD_S, self._take_and_send, self._pump_failed)
        self.port = 0

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Bind 127.0.0.1:port (0: any free port; see .port). Raises OSError if it is taken."""
        self._runtime.start()
        if self.serve_sdk:
            try:
                self._sdk = SdkSide(self.name, self.log, lambda text: self._runtime.call(self.incidents.note, "direct",
                                                                                         text))
            except Exception as exc:  # the v1 side serves sdk.v1 clients too: degrade, don't die
                self.log.warning(f"foxglove-sdk server failed to start ({type(exc).__name__}: {exc}); "
                                 "serving foxglove.sdk.v1 clients with the built-in implementation")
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
                self._pump.stop()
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
        self.detach_source(channel_id)
        if self._sdk is not None:
            self._sdk.remove(channel_id)
        self._runtime.call(self._unadvertise_to_all, channel)

    def channel_known(self, channel_id: int) -> bool:
        return channel_id in self._channels

    def attach_source(self, channel_id: int, source: Source) -> None:
        """From now on take the channel's messages from `source()` (called on the server's loop)."""
        self._runtime.call(self._set_source, channel_id, source)

    def detach_source(self, channel_id: int) -> None:
        self._runtime.call(self._set_source, channel_id, None)

    def publish(self, channel_id: int, receive_ns: int, payload: bytes) -> None:
        """Forward one CDR message with the next batch."""
        channel = self._channels.get(channel_id)
        if channel is None:
            return
        if self._sdk is not None and self._sdk.wants(channel.topic):
            self._sdk.publish(channel_id, [(receive_ns, payload)])
        self._outbox.append((channel_id, receive_ns, payload))
        if not self._one_pump_armed:
            self._one_pump_armed = True
            self._runtime.call(self._runtime.loop.call_later, PUMP_PERIOD_S, self._pump_once)

    def demand(self) -> dict[str, int]:
        """Return the subscribers per topic over both kinds of client."""
        with self._lock:
            demand = dict(self._v1_demand)
        if self._sdk is not None:
            for topic, n in self._sdk.demand().items():
                demand[topic] = demand.get(topic, 0) + n
        return {t: n for t, n in demand.items() if n}

    def counters(self) -> dict[str, int]:
        """Clients, messages, problems and refused connections by reason, for /diagnostics."""
        return asdict(self.stats) | {"open_connections": self._gate.open, "forwarding_errors": self._pump.errors} \
            | self.incidents.counters()

    # -- loop side: data ----------------------------------------------------------------
    def _set_source(self, channel_id: int, source: Source | None) -> None:
        if source is None:
            self._sources.pop(channel_id, None)
        else:
            self._sources[channel_id] = source
        if self._sources:
            self._pump.start()
        else:
            self._pump.stop()

    def _pump_once(self) -> None:
        self._one_pump_armed = False
        self._take_and_send()

    def _take_and_send(self) -> None:
        batch: Batch = []
        while self._outbox:
            batch.append(self._outbox.popleft())
        sources_with_data = 0
        for channel_id, source in list(self._sources.items()):
            messages = source()
            channel = self._channels.get(channel_id)
            if not messages or channel is None:
                continue
            sources_with_data += 1
            if self._sdk is not None and self._sdk.wants(channel.topic):
                self._sdk.publish(channel_id, messages)
            batch.extend((channel_id, receive_ns, payload) for receive_ns, payload in messages)
        if sources_with_data > 1:
            batch.sort(key=itemgetter(1))  # arrival order across topics
        if batch and self._groups:
            deliver(self._groups, batch)
        for client in self._clients:
            if client.held:
                client.release_held()

    def _pump_failed(self, exc: Exception) -> None:
        self.log.error(f"forwarding failed: {type(exc).__name__}: {exc} (logged once; counted as forwarding_errors)")

    # -- loop side: clients -------------------------------------------------------------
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
        self._groups = group_clients(self._clients)

    def apply(self, client: V1Connection, outcome: fp.Outcome) -> None:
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
            self._groups = group_clients(self._clients)

    def note_problem(self, client: V1Connection, problem: str) -> None:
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

    # -- connections --------------------------------------------------------------------
    async def _on_connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        host, port = (writer.get_extra_info("peername") or ("?", 0))[:2]
        peer = f"{host}:{port}"
        admitted = self._gate.enter()
        try:
            head = await self._read_head(reader, peer)
            if head is None:
                return
            request = RequestHead.parse(head)
            refusal = self.policy.check(request.headers, admitted) if request is not None else NOT_HTTP
            if refusal is not None:
                self.incidents.note(refusal.reason, f"{peer}: {refusal.status.value} {refusal.text}")
                writer.write(refusal_response(refusal))
                await asyncio.wait_for(writer.drain(), REFUSAL_DRAIN_S)
            elif self._sdk is not None and fp.SUBPROTOCOL_SDK in request.offered_subprotocols():
                await self._serve_sdk(head, reader, writer, peer)
            else:
                await serve_v1(self, head, reader, writer, peer)
        except (ConnectionError, asyncio.TimeoutError):
            pass
        except Exception as exc:  # one client's failure must never take the server down
            self.stats.problems += 1
            self.log.error(f"foxglove client {peer}: connection failed: {type(exc).__name__}: {exc}")
        finally:
            if admitted:
                self._gate.leave()
            writer.close()

    async def _read_head(self, reader: asyncio.StreamReader, peer: str) -> bytes | None:
        try:
            return await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), self.handshake_timeout_s)
        except asyncio.LimitOverrunError:
            self.incidents.note("request", f"{peer}: request head over {MAX_REQUEST_HEAD} bytes")
        except (asyncio.TimeoutError, asyncio.IncompleteReadError, ConnectionError, OSError) as exc:
            self.incidents.note("idle", f"{peer}: no complete request within {self.handshake_timeout_s:g} s "
                                f"({type(exc).__name__})")
        return None

    def joined(self, client: V1Connection) -> list[fp.Channel]:
        """Count a v1 client that completed its handshake; returns the channels to advertise to it."""
        self._clients.add(client)
        self.stats.clients += 1
        self.stats.clients_total += 1
        self.log.info(f"foxglove client {client.peer} connected ({client.protocol.subprotocol})")
        with self._lock:
            return list(self._channels.values())

    def left(self, client: V1Connection) -> None:
        self._clients.discard(client)
        self.stats.clients -= 1
        for channel_id in client.session.close():
            self._demand_changed(self._topic(channel_id), -1)
        self._groups = group_clients(self._clients)
        self.log.info(f"foxglove client {client.peer} disconnected")

    async def _serve_sdk(self, head: bytes, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                         peer: str) -> None:
        self.stats.clients += 1
        self.stats.sdk_clients += 1
        self.stats.clients_total += 1
        self.log.info(f"foxglove client {peer} connected (foxglove.sdk.v1, served by foxglove-sdk)")
        try:
            await self._sdk.splice(head, reader, writer)
        finally:
            self.stats.clients -= 1
            self.stats.sdk_clients -= 1
            self.log.info(f"foxglove client {peer} disconnected")
