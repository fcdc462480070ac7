// Retrace operator console. Plain browser JavaScript: no build step, no dependencies.
// REST for discrete actions, WS /ws/teleop for driving (20 Hz while a dead-man is held),
// WS /ws/telemetry for live state. Every path that loses control sends a stop.
"use strict";

const TELEOP_HZ = 20;
const TURN_RATE = 0.8;          // rad/s at full turn input (keys / stick)
const GAMEPAD_DEADZONE = 0.12;
const wsBase = (location.protocol === "https:" ? "wss://" : "ws://") + location.host;
const $ = (id) => document.getElementById(id);

const state = {
  keys: new Set(),          // held motion keys
  stick: null,              // {x, y} in [-1, 1] while the on-screen stick is held
  teleop: null,             // WebSocket
  teleopOk: false,
  wasMoving: false,
  seq: 0,
  holder: null,
  mode: "idle",
  activeRunId: null,
  lastRunState: null,
  speedLimit: 0.4,
  vMax: 0.75,
  wMax: 1.2,
  operator: "operator-" + Math.random().toString(36).slice(2, 6),
  sent: 0,                  // teleop messages sent (shown to tests and the curious)
  maxGapMs: 0,              // longest gap between two teleop messages while driving
  lastSentMs: null,
  viserPath: null,
  pointerOverView: false,
};
window.retrace = state;

// ------------------------------------------------------------------ REST helpers

async function api(method, path, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const response = await fetch(path, init);
  if (response.status === 204) return null;
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { detail: text }; }
  if (!response.ok) {
    let detail = data && data.detail;
    if (Array.isArray(detail)) detail = detail.map((d) => d.msg).join("; ");
    throw new Error(detail || response.statusText);
  }
  return data;
}

function show(id, text, isError) {
  const el = $(id);
  el.textContent = text;
  el.classList.toggle("error", !!isError);
}

function fmt(x, digits, unit) {
  return (x === null || x === undefined || !isFinite(x)) ? "–" : x.toFixed(digits) + (unit || "");
}

// ------------------------------------------------------------------ E-STOP

async function estop() {
  releaseAll();
  sendTeleop(0, 0, false);
  try {
    await api("POST", "api/estop", { reason: "operator e-stop" });
    show("run-message", "E-STOP sent", false);
  } catch (error) {
    show("run-message", "E-STOP failed: " + error.message, true);
  }
}
$("estop").addEventListener("click", estop);

// ------------------------------------------------------------------ teleop

const KEY_MAP = {
  w: "fwd", arrowup: "fwd", s: "back", arrowdown: "back",
  a: "left", arrowleft: "left", d: "right", arrowright: "right",
};

function isTyping(event) {
  const t = event.target;
  return t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.tagName === "SELECT");
}

document.addEventListener("keydown", (event) => {
  if (event.key === "Escape") { event.preventDefault(); estop(); return; }
  if (isTyping(event)) return;
  const key = event.key.toLowerCase();
  if (key === " ") { event.preventDefault(); releaseAll(); sendTeleop(0, 0, false); return; }
  if (KEY_MAP[key]) { event.preventDefault(); state.keys.add(KEY_MAP[key]); }
});
document.addEventListener("keyup", (event) => {
  const key = event.key.toLowerCase();
  if (KEY_MAP[key]) state.keys.delete(KEY_MAP[key]);
});

function releaseAll() {
  state.keys.clear();
  state.stick = null;
  resetKnob();
}

function loseFocus() {
  releaseAll();
  sendTeleop(0, 0, false);
  updateFocus();
}
window.addEventListener("blur", () => {
  loseFocus();
  // The viser page focuses itself when it loads: take the keys back unless the operator
  // clicked into the view (the pointer is over it).
  setTimeout(() => {
    if (document.activeElement === $("viser") && !state.pointerOverView) focusPage();
  }, 0);
});
$("viser").addEventListener("pointerenter", () => { state.pointerOverView = true; });
$("viser").addEventListener("pointerleave", () => { state.pointerOverView = false; });
$("viser").addEventListener("load", () => { if (!state.pointerOverView) focusPage(); });
function focusPage() {
  const target = $("controls");
  target.focus({ preventScroll: true });
  updateFocus();
}
document.addEventListener("visibilitychange", () => { if (document.hidden) loseFocus(); });
window.addEventListener("focus", updateFocus);
window.addEventListener("pagehide", () => { sendTeleop(0, 0, false); if (state.teleop) state.teleop.close(); });

function updateFocus() {
  const inView = document.activeElement === $("viser");
  $("status-focus").textContent = inView ? "3-D view" : (document.hasFocus() ? "teleop" : "none");
}
setInterval(updateFocus, 500);

function gamepadInput() {
  const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()) : [];
  const pad = pads.find((p) => p && p.mapping === "standard");
  if (!pad) { $("gamepad-state").textContent = "press any button"; return null; }
  const enabled = pad.buttons[4] && pad.buttons[4].pressed;
  $("gamepad-state").textContent = enabled ? "LB held" : "hold LB";
  if (!enabled) return null;
  const dz = (a) => (Math.abs(a) < GAMEPAD_DEADZONE ? 0 : (a - Math.sign(a) * GAMEPAD_DEADZONE) / (1 - GAMEPAD_DEADZONE));
  return { fwd: -dz(pad.axes[1] || 0), turn: -dz(pad.axes[0] || 0) };
}

function currentCommand() {
  // Returns {v, w, deadman}: deadman is true only while some input is actively held.
  const vLim = Math.min(state.speedLimit, state.vMax);
  const wLim = Math.min(TURN_RATE, state.wMax);
  const pad = gamepadInput();
  if (pad) return { v: pad.fwd * vLim, w: pad.turn * wLim, deadman: true };
  if (state.stick) return { v: -state.stick.y * vLim, w: -state.stick.x * wLim, deadman: true };
  if (state.keys.size) {
    const k = state.keys;
    const fwd = (k.has("fwd") ? 1 : 0) - (k.has("back") ? 1 : 0);
    const turn = (k.has("left") ? 1 : 0) - (k.has("right") ? 1 : 0);
    return { v: fwd * vLim, w: turn * wLim, deadman: true };
  }
  return { v: 0, w: 0, deadman: false };
}

function sendTeleop(v, w, deadman) {
  const ws = state.teleop;
  if (!ws || ws.readyState !== WebSocket.OPEN || !state.teleopOk) return false;
  state.seq += 1;
  const now = performance.now();
  if (deadman && state.lastSentMs !== null && state.wasMoving) {
    state.maxGapMs = Math.max(state.maxGapMs, now - state.lastSentMs);
  }
  state.lastSentMs = now;
  state.sent += 1;
  ws.send(JSON.stringify({ v, w, deadman, seq: state.seq, t_client_ms: Date.now() }));
  return true;
}

let lastTickMs = null;
function teleopTick() {
  const now = performance.now();
  const late = lastTickMs !== null && now - lastTickMs > 250;
  lastTickMs = now;
  const cmd = currentCommand();
  if (cmd.deadman && late) {
    $("view-warning").textContent = "page too slow for smooth teleop" +
      ($("view-toggle").checked ? ": turn the 3-D view off to drive" : "");
  }
  if (cmd.deadman) {
    sendTeleop(cmd.v, cmd.w, true);
    state.wasMoving = true;
  } else if (state.wasMoving) {
    sendTeleop(0, 0, false);   // one explicit stop when the dead-man is released
    state.wasMoving = false;
  }
  $("teleop-command").textContent = cmd.v.toFixed(2) + " m/s, " + cmd.w.toFixed(2) + " rad/s";
}
setInterval(teleopTick, 1000 / TELEOP_HZ);

function connectTeleop() {
  const ws = new WebSocket(wsBase + "/ws/teleop?name=" + encodeURIComponent(state.operator));
  state.teleop = ws;
  state.teleopOk = false;
  ws.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    if (msg.type === "hello") {
      state.teleopOk = true;
      if (msg.limits) { state.vMax = msg.limits.v_mps; state.wMax = msg.limits.w_radps; }
      $("teleop-state").textContent = "yours (" + msg.client_id + ")";
    } else if (msg.type === "busy") {
      state.holder = msg.holder;
      $("teleop-state").textContent = "held by " + msg.holder;
    } else if (msg.type === "error") {
      $("teleop-state").textContent = "refused: " + msg.detail;
    } else if (msg.type === "ack" && state.teleopOk) {
      $("teleop-state").textContent = (msg.v || msg.w) ? "driving" : "yours (stopped)";
    }
  };
  ws.onclose = (event) => {
    state.teleopOk = false;
    if (event.code !== 4409) $("teleop-state").textContent = "disconnected (" + event.code + ")";
    setTimeout(connectTeleop, event.code === 4409 ? 1500 : 1000);
  };
}

// on-screen stick (touch and mouse, via pointer events)
const stick = $("stick");
const knob = $("stick-knob");
function resetKnob() { knob.style.transform = "translate(-50%, -50%)"; }
function stickMove(event) {
  const r = stick.getBoundingClientRect();
  let x = (event.clientX - r.left - r.width / 2) / (r.width / 2);
  let y = (event.clientY - r.top - r.height / 2) / (r.height / 2);
  const n = Math.hypot(x, y);
  if (n > 1) { x /= n; y /= n; }
  state.stick = { x, y };
  knob.style.transform = `translate(calc(-50% + ${x * r.width / 2}px), calc(-50% + ${y * r.height / 2}px))`;
}
stick.addEventListener("pointerdown", (e) => { stick.setPointerCapture(e.pointerId); stickMove(e); });
stick.addEventListener("pointermove", (e) => { if (state.stick) stickMove(e); });
for (const type of ["pointerup", "pointercancel", "lostpointercapture"]) {
  stick.addEventListener(type, () => { state.stick = null; resetKnob(); });
}

// speed limit: scales teleop here and caps autonomous speed on the server
const slider = $("speed-limit");
slider.addEventListener("input", () => {
  state.speedLimit = parseFloat(slider.value);
  $("speed-limit-value").textContent = state.speedLimit.toFixed(2) + " m/s";
});
slider.addEventListener("change", async () => {
  try { await api("PUT", "api/speed_limit", { max_speed_mps: state.speedLimit }); }
  catch (error) { show("run-message", "speed limit: " + error.message, true); }
});

// ------------------------------------------------------------------ telemetry and status

function applyStatus(s) {
  state.mode = s.mode;
  $("status-mode").textContent = s.mode;
  $("status-link").textContent = s.link_ok ? "link ok" : "NO LINK";
  $("status-link").classList.toggle("bad", !s.link_ok);
  const robot = s.robot || {};
  $("status-battery").textContent = fmt(robot.battery_v, 1, " V");
  $("status-camera").textContent = fmt(s.camera_fps, 1, " Hz");
  $("status-loc").textContent = fmt(s.localisation_confidence, 2, "");
  $("status-stop").textContent = s.last_stop_reason || "none";
  $("status-holder").textContent = s.teleop_holder || "free";
  $("teach-start").disabled = s.mode !== "idle";
  $("teach-stop").disabled = s.mode !== "teaching";
  $("run-stop").disabled = s.mode !== "repeating";
  if (s.active_run_id !== undefined && s.active_run_id !== null && s.active_run_id !== state.activeRunId) {
    state.activeRunId = s.active_run_id;   // a run started (here or from another page)
    state.lastRunState = "running";
  }
  if (robot.v_mps !== undefined) $("run-speed").textContent = fmt(robot.v_mps, 2, " m/s");
}

function applyRun(run) {
  if (!run) return;
  // a late "running" snapshot must not overwrite the final state of the same run
  if (run.state === "running" && run.id === state.activeRunId &&
      state.lastRunState !== null && state.lastRunState !== "running") return;
  if (run.id !== undefined) state.activeRunId = run.id;
  // a completed run reached the end of the route: show it as 100 %
  const p = run.state === "completed" ? 1 : Math.max(0, Math.min(1, run.progress || 0));
  $("run-progress").value = p;
  $("run-progress-text").textContent = Math.round(p * 100) + " %";
  $("run-state").textContent = run.state + (run.stop_reason ? " (" + run.stop_reason + ")" : "");
  if (run.state !== state.lastRunState) {
    state.lastRunState = run.state;
    if (run.state !== "running") refreshRuns();
  }
}

function applyTeach(t) {
  if (!t) return;
  $("teach-distance").textContent = fmt(t.length_m, 1, " m");
  $("teach-frames").textContent = String(t.frames);
}

function applyNav(nav) {
  const d = (nav && nav.diagnostics) || {};
  if (d.theta_delta_rad !== undefined && d.theta_delta_rad !== null) {
    $("run-theta").textContent = fmt(d.theta_delta_rad * 180 / Math.PI, 1, "°");
  }
  if (nav && nav.progress !== undefined && state.mode === "repeating" &&
      state.lastRunState === "running") {
    const p = Math.max(0, Math.min(1, nav.progress));
    $("run-progress").value = p;
    $("run-progress-text").textContent = Math.round(p * 100) + " %";
  }
}

function connectTelemetry() {
  const ws = new WebSocket(wsBase + "/ws/telemetry");
  ws.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    if (msg.status) applyStatus(msg.status);
    if (msg.teach) applyTeach(msg.teach);
    if (msg.run) applyRun(msg.run);
    if (msg.nav) applyNav(msg.nav);
  };
  ws.onclose = () => setTimeout(connectTelemetry, 1000);
}

async function refreshStatus() {
  try {
    const s = await api("GET", "api/status");
    $("status-hardware").textContent = s.hardware;
    $("status-version").textContent = s.version;
    applyStatus(s);
    state.viserPath = s.viser_path;
    applyView();
  } catch (error) {
    $("status-mode").textContent = "unreachable";
  }
}

// ------------------------------------------------------------------ live view toggle

(function initViewToggle() {
  const param = new URLSearchParams(location.search).get("view");
  const stored = localStorage.getItem("retrace.view");
  $("view-toggle").checked = param !== null ? param !== "0" : stored !== "0";
  $("view-toggle").addEventListener("change", () => {
    localStorage.setItem("retrace.view", $("view-toggle").checked ? "1" : "0");
    applyView();
  });
})();

function applyView() {
  const frame = $("viser");
  const want = $("view-toggle").checked && state.viserPath ? state.viserPath : "about:blank";
  if (frame.getAttribute("src") !== want) frame.setAttribute("src", want);
  frame.style.visibility = want === "about:blank" ? "hidden" : "visible";
}

// ------------------------------------------------------------------ teaching

$("teach-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  try {
    const r = await api("POST", "api/teach/start", { name: $("teach-name").value });
    show("teach-message", "teaching route " + r.route_id + ": drive it now", false);
    $("teach-name").blur();
  } catch (error) { show("teach-message", error.message, true); }
});
$("teach-stop").addEventListener("click", async () => {
  try {
    const r = await api("POST", "api/teach/stop");
    show("teach-message", `route ${r.route_id}: ${r.length_m.toFixed(1)} m, ${r.frames} frames`, false);
    await refreshRoutes();
    $("references-route").value = String(r.route_id);
  } catch (error) { show("teach-message", error.message, true); }
});

// ------------------------------------------------------------------ routes and references

function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

async function refreshRoutes() {
  let routes;
  try { routes = await api("GET", "api/routes"); } catch (error) { show("routes-message", error.message, true); return; }
  const body = $("routes-table").querySelector("tbody");
  body.replaceChildren();
  const select = $("references-route");
  const previous = select.value;
  select.replaceChildren();
  for (const r of routes) {
    const tr = el("tr", { "data-route-id": r.id });
    const thumb = el("td");
    const img = el("img", { src: r.thumbnail_url, alt: "", class: "thumb", loading: "lazy" });
    img.onerror = () => { img.remove(); };
    thumb.append(img);
    tr.append(thumb, el("td", { class: "route-name" }, r.name + (r.complete ? "" : " (incomplete)")),
      el("td", {}, r.length_m.toFixed(1) + " m"),
      el("td", { class: "route-refs" }, r.reference_count === null ? "–" : String(r.reference_count)),
      el("td", {}, new Date(r.created_unix_s * 1000).toLocaleString()));
    const actions = el("td", { class: "actions" });
    const run = el("button", { class: "route-run", type: "button" }, "Run");
    run.onclick = () => startRun(r.id);
    const rename = el("button", { class: "route-rename", type: "button" }, "Rename");
    rename.onclick = async () => {
      const name = prompt("New name for route " + r.id, r.name);
      if (!name) return;
      try { await api("PATCH", "api/routes/" + r.id, { name }); await refreshRoutes(); }
      catch (error) { show("routes-message", error.message, true); }
    };
    const del = el("button", { class: "route-delete", type: "button" }, "Delete");
    del.onclick = async () => {
      if (!confirm("Delete route " + r.name + " with its runs?")) return;
      try { await api("DELETE", "api/routes/" + r.id); await refreshRoutes(); await refreshRuns(); }
      catch (error) { show("routes-message", error.message, true); }
    };
    actions.append(run, rename, del);
    tr.append(actions);
    body.append(tr);
    select.append(el("option", { value: r.id }, `${r.id}: ${r.name}`));
  }
  if (previous && routes.some((r) => String(r.id) === previous)) select.value = previous;
}

$("references-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const routeId = $("references-route").value;
  if (!routeId) { show("references-result", "no route selected", true); return; }
  show("references-result", "selecting…", false);
  try {
    const r = await api("POST", `api/routes/${routeId}/references`, {
      max_separation_m: parseFloat($("ref-separation").value),
      max_rotation_deg: parseFloat($("ref-rotation").value),
    });
    show("references-result",
      `${r.count} references, ${(r.bytes / 1024).toFixed(1)} KiB (${(r.bytes_per_km / 1e6).toFixed(2)} MB/km), ${r.sharp_turns} sharp turns`, false);
    await refreshRoutes();
  } catch (error) { show("references-result", error.message, true); }
});

// ------------------------------------------------------------------ runs

async function startRun(routeId) {
  try {
    const r = await api("POST", "api/runs", { route_id: routeId, method: $("run-method").value });
    state.activeRunId = r.run_id;
    state.lastRunState = "running";
    show("run-message", "run " + r.run_id + " started", false);
    $("run-progress").value = 0;
    $("run-progress-text").textContent = "0 %";
    pollRun();
  } catch (error) { show("routes-message", error.message, true); }
}

async function pollRun() {
  // Telemetry pushes progress; this poll is the fallback and fetches final metrics.
  if (state.activeRunId === null) return;
  try { applyRun(await api("GET", "api/runs/" + state.activeRunId)); } catch (e) { /* keep polling */ }
  if (state.lastRunState === "running") setTimeout(pollRun, 500);
}

$("run-stop").addEventListener("click", async () => {
  if (state.activeRunId === null) return;
  try { applyRun(await api("POST", `api/runs/${state.activeRunId}/stop`)); }
  catch (error) { show("run-message", error.message, true); }
});

async function refreshRuns() {
  let runs;
  try { runs = await api("GET", "api/runs"); } catch (error) { return; }
  const body = $("runs-table").querySelector("tbody");
  body.replaceChildren();
  for (const r of runs.slice(0, 30)) {
    const m = r.metrics || {};
    const lat = m.lateral_cm || {};
    const along = m.along_cm || {};
    const pair = (x) => (x.avg === undefined || x.avg === null ? "–" : `${fmt(x.avg, 1)} / ${fmt(x.max, 1)}`);
    body.append(Object.assign(el("tr", { "data-run-id": r.id }), {}));
    const tr = body.lastChild;
    tr.append(el("td", {}, String(r.id)), el("td", {}, String(r.route_id)), el("td", {}, r.method),
      el("td", { class: "run-state" }, r.state), el("td", {}, Math.round(r.progress * 100) + " %"),
      el("td", {}, pair(lat)), el("td", {}, pair(along)), el("td", {}, fmt(m.end_error_cm, 1)),
      el("td", {}, fmt(m.loop_hz, 1)),
      el("td", {}, r.stop_reason || ""), el("td", {}, new Date(r.started_unix_s * 1000).toLocaleString()));
  }
}

// ------------------------------------------------------------------ start

refreshStatus();
setInterval(refreshStatus, 2000);
refreshRoutes();
refreshRuns();
connectTeleop();
connectTelemetry();
