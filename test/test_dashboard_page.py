"""The status page between real processes: sim_joint (a scheduled fault) -> monitor -> dashboard -> clients.

Clients: plain HTTP, the page's own WebSocket, and headless Chromium (Debian's package,
driven over the DevTools protocol), which must show the injected label on the faulted
joint's tile; its screenshot is docs/dashboard.png (rewritten with
FAULT_MONITOR_UPDATE_SCREENSHOT=1).
"""

import asyncio
import base64
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import websockets

from conftest import REPO, STARTUP_S, Processes, executable, wait_for
from dashboard_wire import body_of, exchange, get_request, status_code, upgrade_request
from model_fixtures import monitor_model, trained_model

from fault_monitor.dashboards.status_page_server import STATIC_DIR
from fault_monitor.model_io import default_model_path
from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id
from sim_joint.robot import JOINT_NAMES

# F7 (actuator malfunction): among the labels the DCNN recognises most reliably (test recall ~0.9)
FAULTED_JOINT, INJECTED, INJECT_AT_S = "wrist1_joint", "F7", 12.0  # after the monitor is up, so healthy first
PAGE_LINE = re.compile(r"status page on http://127\.0\.0\.1:(\d+)/")
SCREENSHOT = REPO / "docs" / "dashboard.png"
INCIDENT_PERIOD_S = 2.0   # the summary line of refused connections comes within it (default 30 s)
# A live screenshot differs on every run: rewriting the committed one would leave the tree
# dirty after each `make test` (and every artefact stamped ".dirty"). It is written when
# missing or when asked for; otherwise the run's screenshot goes to the test's tmp dir.
UPDATE_SCREENSHOT = os.environ.get("FAULT_MONITOR_UPDATE_SCREENSHOT") == "1"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("page")
    schedule = tmp / "schedule.yaml"
    schedule.write_text(f"faults:\n  - {{at: {INJECT_AT_S}, joint: {FAULTED_JOINT}, label: {INJECTED}}}\n")
    domain = claim_domain_id()
    env = localhost_env(domain)
    procs = Processes(tmp)
    try:
        procs.start([executable("sim_joint"), "--ros-args", "-p", f"schedule:={schedule}"], env, "sim_joint")
        model = monitor_model(tmp)
        procs.start([executable("monitor"), "--ros-args", "-p", f"model_path:={model}"], env, "monitor")
        # the page charts the fused signal with the coefficients of the model the monitor runs
        info = Path(model).with_suffix(".json")
        page = procs.start([executable("dashboard"), "--ros-args", "-p", "port:=0",
                            "-p", f"incident_summary_period:={INCIDENT_PERIOD_S}",
                            *(["-p", f"model_info:={info}"] if info.is_file() else [])], env, "dashboard")
        assert wait_for(lambda: PAGE_LINE.search(Processes.output(page)) or page.poll() is not None, STARTUP_S)
        match = PAGE_LINE.search(Processes.output(page))
        assert match, f"dashboard did not start:\n{Processes.output(page)}"
        yield {"url": f"http://127.0.0.1:{match.group(1)}", "page": page, "port": int(match.group(1)), "domain": domain}
    finally:
        procs.stop_all()
        release_domain_id(domain)


def get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return response.status, response.headers["Content-Type"], response.read()
    except urllib.error.HTTPError as error:
        return error.code, error.headers["Content-Type"], error.read()


def test_the_page_and_its_code_are_served_from_the_package_and_nothing_else(stack):
    status, kind, html = get(stack["url"] + "/")
    assert status == 200 and kind.startswith("text/html") and b'<script src="app.js">' in html
    for name, expected in (("app.js", "text/javascript"), ("style.css", "text/css")):
        status, kind, body = get(f"{stack['url']}/{name}")
        assert status == 200 and kind.startswith(expected) and body == (STATIC_DIR / name).read_bytes()
    assert get(stack["url"] + "/../setup.py")[0] == 404
    for path in STATIC_DIR.iterdir():  # no CDN, no font service: every asset ships with the package
        assert not re.search(rb"(src|href)\s*=\s*[\"']?(https?:)?//", path.read_bytes()), path.name
        assert b"@import" not in path.read_bytes() and b"url(http" not in path.read_bytes()
    assert wait_for(lambda: json.loads(get(stack["url"] + "/state.json")[2])["status"], 60)
    state = json.loads(get(stack["url"] + "/state.json")[2])
    assert [s["joint"] for s in state["status"]] == list(JOINT_NAMES)


def test_websocket_streams_status_changes_and_fused_signal_and_shrugs_off_bad_clients(stack):
    ws_url = stack["url"].replace("http", "ws") + "/ws"

    async def scenario():
        async with websockets.connect(ws_url) as client:
            hello = json.loads(await client.recv())
            # a client that sends junk, and one that vanishes without a close handshake
            async with websockets.connect(ws_url) as rude:
                await rude.recv()
                await rude.send("{garbage")                 # text: counted and ignored
                await rude.send(b"\x00\x01binary")          # binary: the page accepts none, RFC 6455's 1003
                with pytest.raises(websockets.ConnectionClosed) as closed:
                    while True:
                        await asyncio.wait_for(rude.recv(), 10)
                assert closed.value.rcvd.code == 1003
            vanishing = await websockets.connect(ws_url)
            await vanishing.recv()
            vanishing.transport.abort()
            seen: dict[str, dict] = {}
            deadline = time.monotonic() + 60
            while not {"status", "fused"} <= set(seen) and time.monotonic() < deadline:
                message = json.loads(await asyncio.wait_for(client.recv(), 30))
                seen.setdefault(message["type"], message)
            return hello, seen

    hello, seen = asyncio.run(scenario())
    assert hello["type"] == "hello" and hello["labels"]["F6"] == "actuator_offset"
    assert hello["fusion"]["channels"] in (1, 2) and len(hello["fusion"]["a"]) == 6
    assert [s["joint"] for s in seen["status"]["joints"]] == list(JOINT_NAMES)
    fused = seen["fused"]
    assert fused["joints"] == list(JOINT_NAMES) and len(fused["values"]) == 6
    assert all(len(channel) == len(fused["t"]) for joint in fused["values"] for channel in joint)
    log = Processes.output(stack["page"])
    assert wait_for(lambda: "unexpected chars" in Processes.output(stack["page"]), 5), log
    assert stack["page"].poll() is None and "Traceback" not in Processes.output(stack["page"])


def page_status_on_diagnostics(domain: int, accept, timeout: float = 20.0) -> dict[str, str]:
    """Return the dashboard node's own status on /diagnostics, once `accept(values)` holds."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from fault_monitor.ros.fault_label import status_values

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("test_dashboard_page_diagnostics", context=context)
        seen: list[dict[str, str]] = []
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda msg: seen.extend(
            status_values(s) for s in msg.status if s.name == "dashboard: page"), 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (seen and accept(seen[-1])):
            executor.spin_once(timeout_sec=0.2)
        executor.shutdown()
        node.destroy_node()
        assert seen and accept(seen[-1]), f"no dashboard status on /diagnostics that fits: {seen[-1:]}"
        return seen[-1]
    finally:
        rclpy.try_shutdown(context=context)


def test_other_sites_and_rebinding_pages_are_refused_and_counted_on_diagnostics(stack):
    port = stack["port"]
    rebinding = exchange(port, get_request(port, "/state.json", host=f"evil.example:{port}"))
    assert status_code(rebinding) == 403 and "allowed_hosts" in body_of(rebinding)
    assert status_code(exchange(port, upgrade_request(port, "/ws", origin="https://evil.example",
                                                      subprotocol=None))) == 403
    own_page = exchange(port, upgrade_request(port, "/ws", origin=f"http://localhost:{port}", subprotocol=None),
                        timeout=2, headers_only=True)
    assert status_code(own_page) == 101
    values = page_status_on_diagnostics(stack["domain"], lambda v: int(v.get("refused_origin", 0)) >= 1)
    assert int(values["refused_host"]) >= 1 and int(values["refused_capacity"]) == 0
    assert "open_connections" in values and "idle_closed" in values and "protocol_errors" in values
    # The refusal, with its reason: at once if it is the server's first incident, else in the summary line
    # that the incident log writes at most once per incident_summary_period (an earlier test had the first one).
    assert wait_for(lambda: "evil.example" in Processes.output(stack["page"]), INCIDENT_PERIOD_S + 5), \
        Processes.output(stack["page"])
    assert "Traceback" not in Processes.output(stack["page"])


class HeadlessChromium:
    """Debian's chromium, headless, driven over the DevTools protocol (a WebSocket)."""

    def __init__(self, url: str, size: tuple[int, int] = (1400, 1000)) -> None:
        self.profile = tempfile.mkdtemp(prefix="chromium-")
        # without the background-networking flags it keeps trying the (closed) network
        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--hide-scrollbars", f"--user-data-dir={self.profile}", f"--window-size={size[0]},{size[1]}",
             "--remote-debugging-port=0", url], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self.profile) / "DevToolsActivePort"
        assert wait_for(lambda: port_file.is_file() and port_file.read_text().strip(), 30), "chromium did not start"
        port = int(port_file.read_text().split()[0])
        assert wait_for(lambda: self._page_target(port) is not None, 15)
        self.debugger_url = self._page_target(port)["webSocketDebuggerUrl"]
        self._id = 0

    @staticmethod
    def _page_target(port: int) -> dict | None:
        try:
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5))
        except OSError:
            return None
        return next((t for t in targets if t["type"] == "page"), None)

    async def call(self, ws, method: str, **params) -> dict:
        self._id += 1
        await ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            reply = json.loads(await ws.recv())
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    async def evaluate(self, ws, expression: str):
        result = await self.call(ws, "Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium; .ci/run does)")
def test_browser_tile_of_the_faulted_joint_shows_the_injected_label(stack, tmp_path):
    if trained_model() is None:
        pytest.skip(f"no trained model at {default_model_path()} (or $FAULT_MONITOR_TEST_MODEL): an untrained model "
                    "cannot name the fault")
    tile = f'document.querySelector(\'.tile[data-joint="{FAULTED_JOINT}"]\')'
    browser = HeadlessChromium(f"{stack['url']}/#joint={FAULTED_JOINT}")

    async def scenario():
        async with websockets.connect(browser.debugger_url, max_size=None) as ws:
            deadline = time.monotonic() + 120
            shown = None
            while time.monotonic() < deadline:
                shown = await browser.evaluate(ws, f"{tile}?.querySelector('.code').textContent")
                if shown == INJECTED:
                    break
                await asyncio.sleep(0.5)
            await asyncio.sleep(4.0)  # let the charts show a few seconds of the fault
            level = await browser.evaluate(ws, f"{tile}.className")
            log = await browser.evaluate(ws, "document.querySelector('#changes tbody').innerText")
            picture = await browser.call(ws, "Page.captureScreenshot", format="png")
            return shown, level, log, base64.b64decode(picture["data"])

    try:
        shown, level, log, png = asyncio.run(scenario())
    finally:
        browser.close()
    target = SCREENSHOT if UPDATE_SCREENSHOT or not SCREENSHOT.exists() else tmp_path / SCREENSHOT.name
    target.parent.mkdir(exist_ok=True)
    target.write_bytes(png)
    assert shown == INJECTED, f"{FAULTED_JOINT} tile shows {shown!r}, expected {INJECTED} (screenshot {target})"
    assert "level-ERROR" in level and "selected" in level
    assert re.search(rf"{FAULTED_JOINT}\s[^\n]*→ {INJECTED}\b", log), log  # the change is in the log
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
