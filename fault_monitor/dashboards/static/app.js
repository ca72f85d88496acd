// fault_monitor status page. Listens on ws://<this host>/ws; message types are documented in
// fault_monitor/dashboards/live_status.py (hello, status, change, fused). No libraries, no build step.
"use strict";

const CONFIDENCE_WINDOW_S = 60;   // seconds of sensor time on the confidence chart
const FUSED_WINDOW_S = 10;        // ... and on the fused-signal chart
const STALE_AFTER_MS = 3000;      // no /fault_label for this long: the tiles are dimmed
const MAX_LOG_ROWS = 200;
const CHANNEL_COLOURS = ["#2b6cb0", "#d64545"];

const state = {
  labels: {},             // "F6" -> "actuator_offset"
  joints: [],             // joint names, in /fault_label order
  status: {},             // joint -> latest status entry
  confidence: {},         // joint -> [[t_s, confidence], ...]
  fused: {},              // joint -> [[t_s, [channel values]], ...]
  fusion: null,           // coefficients and where they came from
  lastChangeSeq: 0,
  lastStatusAt: 0,        // wall-clock ms of the last status message
  selected: new URLSearchParams(location.hash.slice(1)).get("joint"),
};

// ---------------------------------------------------------------- connection
let retryMs = 1000;

function connect() {
  const socket = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  socket.onopen = () => { retryMs = 1000; setBadge("connection", "live", "badge-live"); };
  socket.onmessage = (event) => handleMessage(JSON.parse(event.data));
  socket.onclose = () => {
    setBadge("connection", `disconnected, retrying in ${retryMs / 1000} s`, "badge-down");
    setTimeout(connect, retryMs);
    retryMs = Math.min(retryMs * 2, 8000);
  };
}

function handleMessage(message) {
  switch (message.type) {
    case "hello": onHello(message); break;
    case "status": onStatus(message.joints); break;
    case "change": onChange(message.change); break;
    case "fused": onFused(message); break;
  }
  render();
}

function onHello(message) {
  state.labels = message.labels;
  state.fusion = message.fusion;
  state.lastChangeSeq = 0;
  document.querySelector("#changes tbody").replaceChildren();
  for (const change of message.changes) onChange(change);
  state.confidence = message.confidence;   // recent history, so the charts start full
  state.fused = {};
  for (const batch of message.fused) onFused(batch);
  onStatus(message.status.joints);
  document.getElementById("fusion-source").textContent =
    `coefficients: ${message.fusion.source}, ${message.fusion.mode}`;
}

function onStatus(entries) {
  if (entries.length === 0) return;
  state.lastStatusAt = Date.now();
  for (const entry of entries) {
    if (!state.joints.includes(entry.joint)) state.joints.push(entry.joint);
    state.status[entry.joint] = entry;
    if (entry.confidence !== null && entry.window_end_ns !== null) {
      const series = (state.confidence[entry.joint] ??= []);
      series.push([entry.window_end_ns / 1e9, entry.confidence]);
      trim(series, CONFIDENCE_WINDOW_S);
    }
  }
  if (!state.selected || !state.joints.includes(state.selected)) state.selected = state.joints[0];
}

function onChange(change) {
  if (change.seq <= state.lastChangeSeq) return;  // already had it in hello
  state.lastChangeSeq = change.seq;
  const row = document.createElement("tr");
  const cells = [
    formatTime(change.stamp_ns),
    change.joint,
    `${change.previous || "—"} → ${change.label || "no label"}`,
    change.confidence === null ? "" : change.confidence.toFixed(2),
    change.message,
  ];
  for (const text of cells) row.appendChild(element("td", text));
  row.children[2].className = `level-${change.level_name}`;
  const body = document.querySelector("#changes tbody");
  body.prepend(row);
  while (body.children.length > MAX_LOG_ROWS) body.lastChild.remove();
  document.getElementById("no-changes").hidden = true;
}

function onFused(message) {
  message.joints.forEach((joint, j) => {
    const series = (state.fused[joint] ??= []);
    message.t.forEach((t, k) => series.push([t, message.values[j].map((channel) => channel[k])]));
    trim(series, FUSED_WINDOW_S);
  });
}

function trim(series, windowS) {
  const newest = series[series.length - 1][0];
  let drop = 0;
  // a stamp jumping backwards (restarted simulation) starts the series over
  while (drop < series.length && (series[drop][0] < newest - windowS || series[drop][0] > newest)) drop++;
  if (drop) series.splice(0, drop);
}

// ---------------------------------------------------------------- tiles
function render() {
  renderTiles();
  for (const span of document.querySelectorAll(".selected-joint")) span.textContent = state.selected ?? "…";
  const joint = state.selected;
  drawChart(document.getElementById("confidence-chart"), {
    series: [{ points: (state.confidence[joint] ?? []).map(([t, c]) => [t, c]), colour: CHANNEL_COLOURS[0],
               label: "confidence" }],
    windowS: CONFIDENCE_WINDOW_S, yMin: 0, yMax: 1,
  });
  const fused = state.fused[joint] ?? [];
  const channels = state.fusion ? state.fusion.channels : 1;
  const names = channels === 1 ? ["a·ΔSensor + b·Actuator"] : ["a·ΔSensor", "b·Actuator"];
  drawChart(document.getElementById("fused-chart"), {
    series: names.map((label, c) => ({ points: fused.map(([t, v]) => [t, v[c]]), colour: CHANNEL_COLOURS[c], label })),
    windowS: FUSED_WINDOW_S,
  });
}

function renderTiles() {
  const container = document.getElementById("tiles");
  for (const joint of state.joints) {
    let tile = container.querySelector(`[data-joint="${CSS.escape(joint)}"]`);
    if (!tile) {
      tile = element("div", "");
      tile.className = "tile";
      tile.dataset.joint = joint;
      tile.tabIndex = 0;
      tile.innerHTML = `<div class="joint"></div><div class="code"></div><div class="name"></div>
        <div class="meter"><div></div></div><div class="confidence"></div><div class="since"></div>
        <div class="state"></div>`;
      tile.querySelector(".joint").textContent = joint;
      tile.addEventListener("click", () => selectJoint(joint));
      tile.addEventListener("keydown", (e) => { if (e.key === "Enter" || e.key === " ") selectJoint(joint); });
      container.appendChild(tile);
    }
    const s = state.status[joint];
    tile.className = `tile level-${s.level_name}${joint === state.selected ? " selected" : ""}`;
    tile.querySelector(".code").textContent = s.label || "—";
    tile.querySelector(".name").textContent = s.label ? (state.labels[s.label] ?? "") : "";
    tile.querySelector(".meter > div").style.width = `${Math.round(100 * (s.confidence ?? 0))}%`;
    tile.querySelector(".confidence").textContent =
      s.confidence === null ? "confidence —" : `confidence ${s.confidence.toFixed(2)}`;
    tile.querySelector(".since").textContent = sinceText(s);
    tile.querySelector(".state").textContent = s.message;
    tile.title = `${joint}: ${s.message} (${s.state}, level ${s.level_name})`;
  }
  const stale = state.lastStatusAt && Date.now() - state.lastStatusAt > STALE_AFTER_MS;
  document.body.classList.toggle("stale-data", Boolean(stale));
  setBadge("freshness", stale ? `no /fault_label for ${Math.round((Date.now() - state.lastStatusAt) / 1000)} s`
                              : "", stale ? "badge-wait" : "");
}

function sinceText(s) {
  if (!s.label || s.since_ns === null) return "";
  const forS = s.window_end_ns !== null ? Math.max(0, (s.window_end_ns - s.since_ns) / 1e9) : null;
  return `since ${formatTime(s.since_ns)}` + (forS === null ? "" : ` (${formatDuration(forS)})`);
}

function selectJoint(joint) {
  state.selected = joint;
  history.replaceState(null, "", `#joint=${encodeURIComponent(joint)}`);
  render();
}

// ---------------------------------------------------------------- charts
// A line chart on a <canvas>: x is sensor time (the newest sample at the right edge),
// y is fixed (yMin/yMax) or fitted to the data.
function drawChart(canvas, { series, windowS, yMin, yMax }) {
  const ratio = window.devicePixelRatio || 1;
  const width = canvas.clientWidth, height = canvas.clientHeight;
  if (canvas.width !== Math.round(width * ratio)) canvas.width = Math.round(width * ratio);
  if (canvas.height !== Math.round(height * ratio)) canvas.height = Math.round(height * ratio);
  const g = canvas.getContext("2d");
  g.setTransform(ratio, 0, 0, ratio, 0, 0);
  g.clearRect(0, 0, width, height);

  const all = series.flatMap((s) => s.points);
  const box = { left: 56, right: width - 10, top: 18, bottom: height - 24 };
  g.font = "11px system-ui, sans-serif";
  if (all.length === 0) {
    g.fillStyle = "#6b7280";
    g.fillText("waiting for data…", box.left + 8, (box.top + box.bottom) / 2);
    return;
  }
  const tMax = Math.max(...all.map((p) => p[0])), tMin = tMax - windowS;
  let lo = yMin ?? Math.min(...all.map((p) => p[1])), hi = yMax ?? Math.max(...all.map((p) => p[1]));
  if (yMin === undefined) { const pad = (hi - lo) * 0.1 || Math.abs(hi) * 0.1 || 1; lo -= pad; hi += pad; }
  const x = (t) => box.left + (box.right - box.left) * (t - tMin) / windowS;
  const y = (v) => box.bottom - (box.bottom - box.top) * (v - lo) / (hi - lo);

  // grid and tick labels
  g.strokeStyle = "#dde1e7"; g.fillStyle = "#6b7280"; g.lineWidth = 1;
  for (let i = 0; i <= 4; i++) {
    const v = lo + (hi - lo) * i / 4, py = y(v);
    g.beginPath(); g.moveTo(box.left, py); g.lineTo(box.right, py); g.stroke();
    g.fillText(formatTick(v, (hi - lo) / 4), 4, py + 4);
  }
  const step = windowS >= 30 ? 10 : 2;
  for (let s = 0; s <= windowS; s += step) {
    const px = x(tMax - s);
    g.beginPath(); g.moveTo(px, box.top); g.lineTo(px, box.bottom); g.stroke();
    g.fillText(s === 0 ? "now" : `−${s} s`, px - 12, height - 8);
  }
  // lines and legend
  series.forEach((s, i) => {
    g.strokeStyle = s.colour; g.lineWidth = 1.5; g.beginPath();
    const visible = s.points.filter((p) => p[0] >= tMin);
    visible.forEach(([t, v], k) => (k ? g.lineTo(x(t), y(v)) : g.moveTo(x(t), y(v))));
    g.stroke();
    if (visible.length) {  // the newest value as a dot, so a single sample shows too
      const [t, v] = visible[visible.length - 1];
      g.fillStyle = s.colour; g.beginPath(); g.arc(x(t), y(v), 3, 0, 2 * Math.PI); g.fill();
    }
    g.fillStyle = s.colour; g.fillText(s.label, box.left + 8 + i * 150, 12);
  });
}

// ---------------------------------------------------------------- helpers
function element(tag, text) { const e = document.createElement(tag); e.textContent = text; return e; }

function setBadge(id, text, cls) {
  const badge = document.getElementById(id);
  badge.textContent = text;
  badge.className = `badge ${cls}`;
}

function formatTime(ns) {
  const d = new Date(ns / 1e6);
  return d.toLocaleTimeString([], { hour12: false }) + "." + String(d.getMilliseconds()).padStart(3, "0");
}

function formatDuration(s) {
  if (s < 60) return `${s.toFixed(s < 10 ? 1 : 0)} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
  return `${Math.floor(s / 3600)} h ${Math.round((s % 3600) / 60)} min`;
}

function formatTick(v, step) {
  // enough decimals to tell neighbouring ticks apart; exponent form for tiny or huge values
  const a = Math.max(Math.abs(v), Math.abs(step));
  if (a >= 1e5 || (a < 1e-3 && a !== 0)) return v.toExponential(1);
  return v.toFixed(Math.max(0, Math.min(6, Math.ceil(-Math.log10(step)) + 1)));
}

setInterval(renderTiles, 1000);  // keeps the "no /fault_label for N s" badge current
connect();
