"""One foxglove.websocket.v1 connection, served by the bridge itself (asyncio streams + websockets' sans-I/O).

websockets' ServerProtocol does the RFC 6455 framing and the close codes it defines itself
(1002 for a framing error such as an unmasked frame or a reserved bit, 1009 for a message over
MAX_CLIENT_MESSAGE); this class adds 1007 for a text message that is not UTF-8 (RFC 6455 8.1)
and hands every complete message to foxglove_protocol.ClientSession.

Data arrives as batches from the server (`send_data`, one write per batch). A client whose
socket buffer holds more than `max_client_buffer` bytes is behind: instead of queueing more,
it keeps only the newest frame of each channel (the others are counted as dropped) and gets
those first once it has drained, so it still ends up with the latest label and state.
Control messages (advertise, status) always go through.
"""

from __future__ import annotations

import asyncio
from typing import Protocol

from websockets.frames import CloseCode, Frame, Opcode
from websockets.protocol import State
from websockets.server import ServerProtocol

from fault_monitor.dashboards import foxglove_protocol as fp
from fault_monitor.dashboards.event_loop import Log
from fault_monitor.dashboards.incidents import IncidentLog

MAX_CLIENT_MESSAGE = 1 << 20          # a Foxglove client sends small JSON; anything bigger is abuse
READ_CHUNK = 1 << 16
REFUSAL_DRAIN_S = 2.0                 # how long a refused client gets to take its answer


class Hub(Protocol):
    """What a connection needs of the FoxgloveServer."""

    name: str
    session_id: str
    log: Log
    stats: object                  # foxglove_server.ServerStats
    max_client_buffer: int
    incidents: IncidentLog

    def channel_known(self, channel_id: int) -> bool: ...
    def apply(self, client: "V1Connection", outcome: fp.Outcome) -> None: ...
    def note_problem(self, client: "V1Connection", problem: str) -> None: ...
    def joined(self, client: "V1Connection") -> list[fp.Channel]: ...
    def left(self, client: "V1Connection") -> None: ...


async def serve_v1(hub: Hub, head: bytes, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                   peer: str) -> None:
    """One client's whole session: the handshake, serverInfo and advertise, then its messages until it goes."""
    client = open_connection(hub, head, reader, writer, peer)
    if client is None:
        await asyncio.wait_for(writer.drain(), REFUSAL_DRAIN_S)
        return
    channels = hub.joined(client)
    try:
        client.send_text(fp.server_info(hub.name, hub.session_id))
        client.advertise(channels)
        await client.run()
    finally:
        hub.left(client)


def open_connection(hub: Hub, head: bytes, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                    peer: str) -> "V1Connection | None":
    """Complete the opening handshake of `head` (the request, already read).

    Returns None when the handshake is refused (the refusal is written and counted).
    """
    protocol = ServerProtocol(subprotocols=[fp.SUBPROTOCOL_V1, fp.SUBPROTOCOL_SDK], max_size=MAX_CLIENT_MESSAGE)
    protocol.receive_data(head)
    requests = protocol.events_received()
    if requests:
        response = protocol.accept(requests[0])
        protocol.send_response(response)
        refused = response.status_code != 101
        body = (response.body or b"").decode(errors="replace").strip().splitlines()
        reason = f"{response.status_code} {body[0] if body else response.reason_phrase}"
    else:  # websockets queued its own 400
        refused, reason = True, f"400 {protocol.handshake_exc}"
    for data in protocol.data_to_send():
        writer.write(data)
    if refused:
        hub.incidents.note("request", f"{peer}: WebSocket handshake refused ({reason})")
        return None
    return V1Connection(hub, protocol, reader, writer, peer)


class V1Connection:
    """One foxglove.websocket.v1 client (runs on the server's loop)."""

    def __init__(self, hub: Hub, protocol: ServerProtocol, reader: asyncio.StreamReader,
                 writer: asyncio.StreamWriter, peer: str) -> None:
        self.hub = hub
        self.protocol = protocol
        self.reader = reader
        self.writer = writer
        self.peer = peer
        self.session = fp.ClientSession(hub.channel_known)
        self.advertised: set[int] = set()
        self.held: dict[int, bytes] = {}       # channel id -> newest frame, while the client is behind
        self.behind = False
        self._fragments: list[bytes] = []
        self._fragment_opcode: Opcode | None = None

    @property
    def is_open(self) -> bool:
        return self.protocol.state is State.OPEN and not self.writer.is_closing()

    # -- sending ------------------------------------------------------------------------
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

    def send_data(self, data: bytes, frames: list[bytes], channels: list[int]) -> None:
        """Write one batch: `data` is b"".join(frames), frames[i] a Message Data frame of channels[i]."""
        if not self.is_open:
            return
        stats = self.hub.stats
        if self.writer.transport.get_write_buffer_size() > self.hub.max_client_buffer:
            for frame, channel_id in zip(frames, channels):
                if channel_id in self.held:
                    stats.dropped += 1
                self.held[channel_id] = frame
            if not self.behind:
                self.behind = True
                self.hub.log.warning(f"foxglove client {self.peer}: too slow, dropping messages (keeping the newest "
                                     "of each topic) until it catches up")
                self.send_text(fp.status(fp.StatusLevel.WARNING, "server: you are not keeping up; older messages "
                                         "are being dropped, the newest of each topic is kept"))
            return
        self.release_held()
        stats.sent += len(frames)
        self.writer.write(data)

    def release_held(self) -> None:
        """Once the client has drained: the newest frame of each channel that it missed meanwhile."""
        if self.writer.transport.get_write_buffer_size() > self.hub.max_client_buffer:
            return
        self.behind = False
        if self.held and self.is_open:
            self.hub.stats.sent += len(self.held)
            self.writer.write(b"".join(self.held.values()))
        self.held.clear()

    # -- receiving ----------------------------------------------------------------------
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
            if self.protocol.parser_exc is not None:  # framing error: websockets sent the close frame
                self._violation(f"WebSocket protocol error: {self.protocol.parser_exc}")
                return

    def _violation(self, text: str) -> None:
        self.session.problem_count += 1
        self.hub.incidents.note("protocol", f"foxglove client {self.peer}: {text}; connection closed")

    def _on_frame(self, frame: Frame) -> None:
        if frame.opcode in (Opcode.TEXT, Opcode.BINARY):
            self._fragment_opcode, self._fragments = frame.opcode, [frame.data]
        elif frame.opcode is Opcode.CONT and self._fragment_opcode is not None:
            self._fragments.append(frame.data)
        else:
            return  # ping, pong, close: the sans-I/O protocol answers those itself
        if not frame.fin:
            return
        data, opcode = b"".join(self._fragments), self._fragment_opcode
        self._fragment_opcode, self._fragments = None, []
        if opcode is Opcode.BINARY:
            self.hub.apply(self, self.session.handle_binary(data))
            return
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            self._violation(f"text message is not UTF-8 ({exc.reason} at byte {exc.start}), close code 1007")
            self.protocol.fail(CloseCode.INVALID_DATA, "text message is not valid UTF-8")
            return
        self.hub.apply(self, self.session.handle_text(text))
