// Retrace operator console. Plain browser JavaScript (ES modules): no build step.
// REST for discrete actions, WS /ws/teleop for driving (from a Web Worker, see teleop.js),
// WS /ws/telemetry for live state. Every path that loses control sends a stop.
import { $, api, el, fmt, show, wrapDeg } from "./util.js";
import { initTeleop } from "./teleop.js";
import { initView } from "./view.js";

const wsBase = (location.protocol === "https:" ? "wss://" : "ws://") + location.host;

const state = {
  mode: "idle",
  hardware: null,
  estop: false,
  runActive: false,
  activeRunId: null,
  run: null,                // the run shown in the Run panel (RunPublic-like)
  lastRouteId: null,        // the route last asked to run
  speedLimit: 0.4,
  speedEditedMs: -Infinity, // when the operator last moved the slider
  vMax: 0.75,
  wMax: 1.2,
  operator: "operator-" + Math.random().toString(36).slice(2, 6),
  sent: 0,                  // teleop messages sent (from the worker; for tests and the curious)
  maxGapMs: 0,
  viserPath: null,
};
window.retrace = state;

const view = initView(state);
const teleop = initTeleop(state, {
  onEstop: estop,
  onSpace: spaceStop,
  onEstopState: setEstop,
});

// ------------------------------------------------------------------ E-STOP

async function estop() {
  teleop.releaseAll();
  setEstop(true, "operator e-stop");
  try {
    await api("POST", "api/estop", { reason: "operator e-stop" });
    show("run-message", "E-STOP sent", false);
    refreshStatus();
  } catch (error) {
    show("run-message", "E-STOP failed: " + error.message, true);
  }
}
$("estop").addEventListener("click", estop);

async function releaseEstop() {
  try {
    await api("POST", "api/estop/release");
    setEstop(false, null);
    show("run-message", "E-STOP released", false);
  } catch (error) {
    show("run-message", "release failed: " + error.message, true);
  }
}
$("estop-release").addEventListener("click", releaseEstop);

/** Show (or clear) the latched E-STOP: banner, release button, teleop inputs dropped. */
function setEstop(latched, reason) {
  const changed = latched !== state.estop;
  state.estop = latched;
  if (reason) state.estopReason = reason;
  document.body.classList.toggle("estopped", latched);
  $("estop-banner").hidden = !latched;
  $("estop-reason").textContent = latched ? (state.estopReason || "operator") : "";
  if (changed) teleop.estopChanged(latched);
  if (!latched) teleop.estopCleared();
}

/** Space: stop the autonomous run if one is active (teleop has already been released). */
async function spaceStop() {
  if (!state.runActive || state.activeRunId === null) return;
  try {
    renderRun(await api("POST", `api/runs/${state.activeRunId}/stop`));
    show("run-message", "run stopped (Space)", false);
  } catch (error) { show("run-message", error.message, true); }
}

// ------------------------------------------------------------------ speed limit

const slider = $("speed-limit");
function showSpeedLimit(mps) {
  state.speedLimit = mps;
  if (mps > parseFloat(slider.max)) slider.max = String(mps);
  slider.value = String(mps);
  $("speed-limit-value").textContent = mps.toFixed(2) + " m/s";
}
slider.addEventListener("input", () => {
  state.speedEditedMs = performance.now();
  state.speedLimit = parseFloat(slider.value);
  $("speed-limit-value").textContent = state.speedLimit.toFixed(2) + " m/s";
});
slider.addEventListener("change", async () => {
  state.speedEditedMs = performance.now();
  try {
    const r = await api("PUT", "api/speed_limit", { max_speed_mps: parseFloat(slider.value) });
    showSpeedLimit(r.max_speed_mps);
  } catch (error) { show("run-message", "speed limit: " + error.message, true); }
});

// ------------------------------------------------------------------ status

function applyStatus(s) {
  state.mode = s.mode;
  $("status-mode").textContent = s.mode;
  $("status-link").textContent = s.link_ok ? "link ok" : "NO LINK";
  $("status-link").classList.toggle("bad", !s.link_ok);
  const robot = s.robot || {};
  $("status-battery").textContent = fmt(robot.battery_v, 1, " V");
  $("status-camera").textContent = fmt(s.camera_fps, 1, " Hz");
  $("status-loc").textContent = fmt(s.localisation_confidence, 2, "");
  setText("status-stop", s.last_stop_reason || "none");
  setText("status-holder", s.teleop_holder || "free");
  teleop.holderFromStatus(s.teleop_holder === undefined ? undefined : s.teleop_holder);
  $("teach-start").disabled = s.mode !== "idle";
  $("teach-stop").disabled = s.mode !== "teaching";
  if (s.estop !== undefined) setEstop(!!s.estop, s.estop_reason || null);
  else if (state.estop) setEstop(false, null);   // a server without a latching E-STOP
  if (s.speed_limit_mps !== undefined && s.speed_limit_mps !== null &&
      performance.now() - state.speedEditedMs > 1500) showSpeedLimit(s.speed_limit_mps);
  applyRunActivity(s);
  if (robot.v_mps !== undefined) $("run-speed").textContent = fmt(robot.v_mps, 2, " m/s");
  if (robot.theta_deg !== undefined) {
    $("robot-pose").textContent =
      `${fmt(robot.x_m, 2)}, ${fmt(robot.y_m, 2)} m, ${fmt(wrapDeg(robot.theta_deg), 1, "°")}`;
  }
}

/** A text that may be long: full text in the tooltip, ellipsis in the header. */
function setText(id, text) {
  $(id).textContent = text;
  $(id).title = text;
}

function applyRunActivity(s) {
  const active = s.mode === "repeating" && s.active_run_id !== undefined && s.active_run_id !== null;
  $("run-stop").disabled = !active;
  if (active && s.active_run_id !== state.activeRunId) {
    state.activeRunId = s.active_run_id;   // a run started (here or from another page)
    loadRun(s.active_run_id);
  }
  if (active !== state.runActive) {
    state.runActive = active;
    teleop.runChanged();
    if (!active && state.activeRunId !== null) loadRun(state.activeRunId);
  }
}

async function refreshStatus() {
  try {
    const s = await api("GET", "api/status");
    state.hardware = s.hardware;
    $("status-hardware").textContent = s.hardware;
    $("status-version").textContent = s.version;
    $("sim-to-start").hidden = s.hardware !== "sim";
    applyStatus(s);
    state.viserPath = s.viser_path;
    view.apply();
  } catch (error) {
    $("status-mode").textContent = "unreachable";
  }
}

// ------------------------------------------------------------------ telemetry

function connectTelemetry() {
  const ws = new WebSocket(wsBase + "/ws/telemetry");
  ws.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    if (msg.status) applyStatus(msg.status);
    if (msg.teach) applyTeach(msg.teach);
    if (msg.run) applyRunTelemetry(msg.run);
    if (msg.nav) applyNav(msg.nav);
  };
  ws.onclose = () => setTimeout(connectTelemetry, 1000);
}

function applyTeach(t) {
  $("teach-distance").textContent = fmt(t.length_m, 1, " m");
  $("teach-frames").textContent = String(t.frames);
}

function applyNav(nav) {
  const d = (nav && nav.diagnostics) || {};
  if (d.theta_delta_rad !== undefined && d.theta_delta_rad !== null) {
    $("run-theta").textContent = fmt(wrapDeg(d.theta_delta_rad * 180 / Math.PI), 1, "°");
  }
  if (nav && nav.progress !== undefined && state.runActive && state.run &&
      state.run.state === "running") {
    renderProgress(nav.progress);
  }
}

// ------------------------------------------------------------------ the Run panel

/** Telemetry's `run` topic is a hint: only a run the status calls active is trusted as
 * running; anything else is read from `GET /api/runs/{id}` (a fresh page may get the last
 * snapshot of a run that has long finished). */
function applyRunTelemetry(run) {
  const id = run.id !== undefined ? run.id : run.run_id;
  if (run.state === "running" && !(state.runActive && id === state.activeRunId)) {
    if (id !== undefined && id !== null) loadRun(id);
    return;
  }
  renderRun({ ...run, id });
}

const loading = new Set();
async function loadRun(runId) {
  if (loading.has(runId)) return;
  loading.add(runId);
  try { renderRun(await api("GET", "api/runs/" + runId)); } catch (e) { /* keep what is shown */ }
  finally { loading.delete(runId); }
}

function renderProgress(progress) {
  const p = Math.max(0, Math.min(1, progress || 0));
  $("run-progress").value = p;
  $("run-progress-text").textContent = Math.round(p * 100) + " %";
}

function renderRun(run) {
  if (!run) return;
  const id = run.id !== undefined ? run.id : run.run_id;
  const shown = state.run;
  // a late "running" snapshot must not overwrite the final state of the same run
  if (shown && shown.id === id && shown.state !== "running" && run.state === "running") return;
  state.run = { ...run, id };
  // a completed run reached the end of the route: show it as 100 %
  renderProgress(run.state === "completed" ? 1 : run.progress);
  $("run-state").textContent = `#${id} ${run.state}` + (run.stop_reason ? ` (${run.stop_reason})` : "");
  $("run-state").dataset.state = run.state;
  if (!shown || shown.id !== id || shown.state !== run.state) {
    if (run.state !== "running") refreshRuns();
  }
}

async function pollRun() {
  // Telemetry pushes progress; this poll is the fallback and fetches final metrics.
  if (state.activeRunId === null) return;
  await loadRun(state.activeRunId);
  if (state.run && state.run.state === "running") setTimeout(pollRun, 500);
}

async function startRun(routeId) {
  state.lastRouteId = routeId;
  updateSimButton();
  show("routes-message", "", false);
  $("run-hint").textContent = "";
  try {
    const r = await api("POST", "api/runs", { route_id: routeId, method: $("run-method").value });
    state.activeRunId = r.run_id;
    renderRun({ id: r.run_id, state: "running", progress: 0, stop_reason: null });
    show("run-message", `run ${r.run_id} started` + (r.notice ? ": " + r.notice : ""), false);
    pollRun();
  } catch (error) {
    show("run-message", "run refused: " + error.message, true);
    $("run-hint").textContent = error.hint || "";
  }
}

$("run-stop").addEventListener("click", async () => {
  if (state.activeRunId === null) return;
  try { renderRun(await api("POST", `api/runs/${state.activeRunId}/stop`)); }
  catch (error) { show("run-message", error.message, true); }
});

function selectedRouteId() {
  if (state.lastRouteId !== null) return state.lastRouteId;
  const v = $("references-route").value;
  return v ? parseInt(v, 10) : null;
}

function updateSimButton() {
  const id = selectedRouteId();
  $("sim-to-start").textContent = "Put robot at route start" + (id !== null ? ` (route ${id})` : "");
  $("sim-to-start").disabled = id === null;
}

$("sim-to-start").addEventListener("click", async () => {
  const routeId = selectedRouteId();
  if (routeId === null) return;
  try {
    await api("POST", "api/sim/to_route_start", { route_id: routeId });
    show("run-message", `robot placed at the start of route ${routeId}`, false);
    $("run-hint").textContent = "";
  } catch (error) { show("run-message", error.message, true); }
});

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
    state.lastRouteId = r.route_id;
    updateSimButton();
  } catch (error) { show("teach-message", error.message, true); }
});

// ------------------------------------------------------------------ routes and references

function routeRow(r) {
  const tr = el("tr", { "data-route-id": r.id });
  const thumb = el("td", { class: "thumb-cell" });
  const img = el("img", { src: r.thumbnail_url, alt: "", class: "thumb", loading: "lazy" });
  img.onerror = () => { img.remove(); };
  thumb.append(img);
  const name = r.name + (r.complete ? "" : " (incomplete)");
  tr.append(thumb, el("td", { class: "route-name", title: name }, name),
    el("td", {}, r.length_m.toFixed(1) + " m"),
    el("td", { class: "route-refs" }, r.reference_count === null ? "–" : String(r.reference_count)),
    el("td", { class: "date" }, shortDate(r.created_unix_s)));
  const actions = el("td", { class: "actions" });
  actions.append(
    button("route-run", "Run", () => startRun(r.id)),
    button("route-rename", "Rename", () => renameRoute(r)),
    button("route-delete", "Delete", () => deleteRoute(r)));
  tr.append(actions);
  return tr;
}

function button(cls, text, onClick) {
  const b = el("button", { class: cls, type: "button" }, text);
  b.onclick = onClick;
  return b;
}

async function renameRoute(r) {
  const name = prompt("New name for route " + r.id, r.name);
  if (!name) return;
  try { await api("PATCH", "api/routes/" + r.id, { name }); await refreshRoutes(); }
  catch (error) { show("routes-message", error.message, true); }
}

async function deleteRoute(r) {
  if (!confirm("Delete route " + r.name + " with its runs?")) return;
  try { await api("DELETE", "api/routes/" + r.id); await refreshRoutes(); await refreshRuns(); }
  catch (error) { show("routes-message", error.message, true); }
}

async function refreshRoutes() {
  let routes;
  try { routes = await api("GET", "api/routes"); } catch (error) { show("routes-message", error.message, true); return; }
  $("routes-table").querySelector("tbody").replaceChildren(...routes.map(routeRow));
  const select = $("references-route");
  const previous = select.value;
  select.replaceChildren(...routes.map((r) => el("option", { value: r.id }, `${r.id}: ${r.name}`)));
  if (previous && routes.some((r) => String(r.id) === previous)) select.value = previous;
  updateSimButton();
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
$("references-route").addEventListener("change", () => {
  state.lastRouteId = parseInt($("references-route").value, 10);
  updateSimButton();
});

// ------------------------------------------------------------------ run history

const pair = (x) => (!x || x.avg === undefined || x.avg === null ? "–" : `${fmt(x.avg, 1)} / ${fmt(x.max, 1)}`);

/** Worst lateral error anywhere on the route (every sample), when the server measured it:
 * `metrics.lateral_route_cm = {max, avg}`, else the older `max_lateral_anywhere_cm`. */
function routeLateralCell(m) {
  const route = m.lateral_route_cm;
  if (route && route.max !== undefined && route.max !== null) {
    return el("td", { class: "run-lateral-route", title: `over every sample: avg ${fmt(route.avg, 1)} cm` },
      fmt(route.max, 1));
  }
  return el("td", { class: "run-lateral-route" }, fmt(m.max_lateral_anywhere_cm, 1));
}

function runRow(r) {
  const m = r.metrics || {};
  const tr = el("tr", { "data-run-id": r.id });
  const result = r.state + (r.stop_reason ? ": " + r.stop_reason : "");
  tr.append(el("td", {}, String(r.id)), el("td", {}, String(r.route_id)),
    el("td", {}, r.method === "matsumoto" ? "mats." : r.method),
    el("td", { class: "run-state", title: result }, result),
    el("td", {}, Math.round(r.progress * 100) + " %"),
    el("td", { class: "run-lateral" }, pair(m.lateral_cm)),
    routeLateralCell(m),
    el("td", {}, pair(m.along_cm)),
    el("td", { class: "run-end" }, r.state === "completed" ? fmt(m.end_error_cm, 1) : "–"),
    el("td", {}, fmt(m.loop_hz, 0)),
    el("td", { class: "date" }, shortDate(r.started_unix_s)));
  return tr;
}

/** "MM-DD hh:mm", local time (the full date is in the tooltip of the row's cell). */
function shortDate(unixS) {
  const d = new Date(unixS * 1000);
  const two = (n) => String(n).padStart(2, "0");
  return `${two(d.getMonth() + 1)}-${two(d.getDate())} ${two(d.getHours())}:${two(d.getMinutes())}`;
}

async function refreshRuns() {
  let runs;
  try { runs = await api("GET", "api/runs"); } catch (error) { return; }
  $("runs-table").querySelector("tbody").replaceChildren(...runs.slice(0, 30).map(runRow));
  if (state.run === null && runs.length) renderRun(runs[0]);   // a fresh page: the latest run
}

// ------------------------------------------------------------------ start

refreshStatus();
setInterval(refreshStatus, 2000);
refreshRoutes();
refreshRuns();
connectTelemetry();
