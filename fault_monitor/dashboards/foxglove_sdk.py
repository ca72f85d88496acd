"""foxglove-sdk's server on an internal port, for the clients that speak foxglove.sdk.v1.

The bridge's router checks a client's request (Host, Origin, the connection cap) and then
splices its bytes to this server. The internal port must not be a way around those checks:
a web page can find it by trying ports. So the SDK serves TLS there, with a certificate made
at start-up that no browser trusts (a browser can neither speak plain ws:// to it nor
complete wss://), and the router is its only client. foxglove-sdk logs a refused TLS
handshake as an error line per connection; those are counted as incidents instead.
Needs the `openssl` command; without it the bridge serves foxglove.sdk.v1 clients itself.
"""

from __future__ import annotations

import asyncio
import logging
import ssl
import subprocess
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

from fault_monitor.dashboards import foxglove_protocol as fp
from fault_monitor.dashboards.event_loop import Log

SDK_LOGGER = "foxglove"                 # foxglove-sdk logs through Python logging, under this name
READ_CHUNK = 1 << 16


def self_signed_certificate() -> tuple[bytes, bytes]:
    """(certificate, key) in PEM for 127.0.0.1, made by `openssl` (raises OSError or CalledProcessError)."""
    with tempfile.TemporaryDirectory(prefix="dashboard_bridge_") as folder:
        key, cert = Path(folder) / "key.pem", Path(folder) / "cert.pem"
        subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                        "-nodes", "-days", "3650", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
                        "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True, timeout=30)
        return cert.read_bytes(), key.read_bytes()


class _SdkLogHandler(logging.Handler):
    """foxglove-sdk's log lines: refused handshakes are counted (`on_direct`), the rest go to the node's log."""

    def __init__(self, log: Log, on_direct: Callable[[str], None]) -> None:
        super().__init__(logging.WARNING)
        self.node_log = log
        self.on_direct = on_direct

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if "handshake failed" in text:
            self.on_direct(text)
        else:
            self.node_log.warning(f"foxglove-sdk: {text}")


class SdkSide:
    """foxglove-sdk's server on an internal TLS port; `publish` and `demand` from any thread."""

    def __init__(self, name: str, log: Log, on_direct: Callable[[str], None]) -> None:
        import foxglove

        self._foxglove = foxglove
        self._lock = threading.Lock()
        self.subscribers: dict[str, int] = {}
        self.channels: dict[int, object] = {}
        certificate, key = self_signed_certificate()
        self.client_tls = ssl.create_default_context(cadata=certificate.decode())  # trusts this certificate only
        self._log_handler = _SdkLogHandler(log, on_direct)
        sdk_logger = logging.getLogger(SDK_LOGGER)
        sdk_logger.addHandler(self._log_handler)
        sdk_logger.propagate = False
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self.context,
                                            server_listener=self, tls_cert=certificate, tls_key=key)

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

    def wants(self, topic: str) -> bool:
        return bool(self.subscribers.get(topic))

    def publish(self, channel_id: int, batch: list[tuple[int, bytes]]) -> None:
        sdk_channel = self.channels.get(channel_id)
        if sdk_channel is not None:
            for receive_ns, payload in batch:
                sdk_channel.log(payload, log_time=receive_ns)

    async def splice(self, head: bytes, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Relay one client, whose request `head` was read and checked, until either side ends."""
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.port, ssl=self.client_tls,
                                                             server_hostname="127.0.0.1")
        up_writer.write(head)
        pumps = [asyncio.create_task(_pump(reader, up_writer)), asyncio.create_task(_pump(up_reader, writer))]
        try:
            await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in pumps:
                task.cancel()
            up_writer.close()

    def stop(self) -> None:
        self.server.stop()
        sdk_logger = logging.getLogger(SDK_LOGGER)
        sdk_logger.removeHandler(self._log_handler)


async def _pump(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
    try:
        while data := await source.read(READ_CHUNK):
            sink.write(data)
            await sink.drain()
    except (ConnectionError, OSError, ssl.SSLError):
        pass
