// The Trajectory panel (`#trajectory-panel`): the run picked in the Run history table,
// plotted from `GET /api/runs/{id}/trajectory` — its path over the taught route (top view),
// lateral error and ICC peak along the route, the stop marked — with downloads (MCAP, CSV).
// Owns `state` = {runId, trajectory}: the run shown and its data.
import { api } from "./api.js";
import { $, fmt, show } from "./util.js";

const SVG = "http://www.w3.org/2000/svg";

function svgEl(tag, attrs) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  return node;
}

/** Map data (x, y) into a W x H box with a margin; y grows upwards when `flipY`. */
function scaler(xs, ys, w, h, { equal = false, flipY = true, margin = 24 } = {}) {
  const finite = (a) => a.filter((v) => v !== null && isFinite(v));
  const fx = finite(xs), fy = finite(ys);
  let x0 = Math.min(...fx), x1 = Math.max(...fx), y0 = Math.min(...fy), y1 = Math.max(...fy);
  if (!(x1 > x0)) { x0 -= 0.5; x1 += 0.5; }
  if (!(y1 > y0)) { y0 -= 0.5; y1 += 0.5; }
  let sx = (w - 2 * margin) / (x1 - x0), sy = (h - 2 * margin) / (y1 - y0);
  if (equal) { sx = sy = Math.min(sx, sy); }
  return {
    x: (v) => margin + (v - x0) * sx,
    y: (v) => (flipY ? h - margin - (v - y0) * sy : margin + (v - y0) * sy),
    x0, x1, y0, y1,
  };
}

function polyline(points, s, attrs) {
  const d = points.filter(([x, y]) => x !== null && y !== null && isFinite(x) && isFinite(y))
    .map(([x, y]) => `${s.x(x).toFixed(1)},${s.y(y).toFixed(1)}`).join(" ");
  return svgEl("polyline", { points: d, fill: "none", ...attrs });
}

function label(x, y, text, attrs = {}) {
  const t = svgEl("text", { x, y, "font-size": 11, fill: "currentColor", ...attrs });
  t.textContent = text;
  return t;
}

/** The top view: the taught route (red) and the run (blue: truth, else the estimate). */
function topView(svg, t) {
  const w = +svg.getAttribute("width"), h = +svg.getAttribute("height");
  const run = t.samples.map((p) => (p.truth ? [p.truth.x_m, p.truth.y_m] : [p.estimate.x_m, p.estimate.y_m]));
  const s = scaler([...t.taught_xy.map((p) => p[0]), ...run.map((p) => p[0])],
    [...t.taught_xy.map((p) => p[1]), ...run.map((p) => p[1])], w, h, { equal: true });
  svg.replaceChildren(
    polyline(t.taught_xy, s, { stroke: "#d33", "stroke-width": 3, class: "taught" }),
    polyline(run, s, { stroke: "#39f", "stroke-width": 1.5, class: "run-path" }),
    label(6, 14, `top view (${t.frame} frame): taught red, run blue`),
  );
  for (const stop of t.stops) {
    const last = run[run.length - 1];
    if (!last) continue;
    svg.append(svgEl("circle", { cx: s.x(last[0]), cy: s.y(last[1]), r: 4, fill: "#fa0", class: "stop-mark" }),
      label(s.x(last[0]) + 6, s.y(last[1]) - 6, stop.reason));
  }
}

/** One series along the route (x = distance, m) with its stop marker. */
function alongRoute(svg, t, values, { name, unit, colour, cls }) {
  const w = +svg.getAttribute("width"), h = +svg.getAttribute("height");
  const xs = t.samples.map((p) => p.distance_m);
  const pts = xs.map((x, i) => [x, values[i]]);
  svg.replaceChildren(label(6, 14, `${name} (${unit}) along the route (m)`));
  if (!values.some((v) => v !== null && isFinite(v))) {
    svg.append(label(6, 32, "not recorded for this run"));
    return;
  }
  const s = scaler(xs, [...values, 0], w, h);
  svg.append(
    svgEl("line", { x1: s.x(s.x0), x2: s.x(s.x1), y1: s.y(0), y2: s.y(0), stroke: "#666" }),
    polyline(pts, s, { stroke: colour, "stroke-width": 1.5, class: cls }),
    label(w - 60, h - 6, `${fmt(s.x1, 1)} m`), label(2, s.y(s.y1) + 4, fmt(s.y1, 2)),
  );
  for (const stop of t.stops) {
    const x = s.x(stop.distance_m);
    svg.append(svgEl("line", { x1: x, x2: x, y1: 18, y2: h - 18, stroke: "#fa0", "stroke-dasharray": "4 3", class: "stop-mark" }),
      label(Math.min(x + 3, w - 120), 28, stop.reason));
  }
}

/** hooks: `picked(runId)` (a run was picked: the panel's other parts follow it). */
export function initTrajectory(hooks) {
  const state = { runId: null, trajectory: null };

  async function showRun(runId) {
    state.runId = runId;
    hooks.picked(runId);
    $("trajectory-panel").hidden = false;
    $("trajectory-title").textContent = `run #${runId}`;
    $("trajectory-mcap").href = `api/runs/${runId}/export.mcap`;
    $("trajectory-csv").href = `api/runs/${runId}/trajectory.csv`;
    show("trajectory-message", "loading…", false);
    let t;
    try { t = await api("GET", `api/runs/${runId}/trajectory`); }
    catch (error) { show("trajectory-message", error.message, true); return; }
    if (state.runId !== runId) return;  // another run was picked meanwhile
    state.trajectory = t;
    $("trajectory-route-mcap").href = `api/routes/${t.route_id}/export.mcap`;
    const stop = t.stops.length ? `, ${t.stops[0].reason}` : "";
    show("trajectory-message", `${t.samples.length} steps on route ${t.route_id}${stop}`, false);
    if (!t.samples.length) return;
    topView($("trajectory-top"), t);
    alongRoute($("trajectory-lateral"), t, t.samples.map((p) => p.lateral_cm),
      { name: "lateral error", unit: "cm", colour: "#39f", cls: "lateral" });
    alongRoute($("trajectory-peak"), t, t.samples.map((p) => p.peak),
      { name: "ICC peak", unit: "score", colour: "#3c6", cls: "peak" });
  }

  // a click on a Run history row picks that run
  $("runs-table").querySelector("tbody").addEventListener("click", (event) => {
    const row = event.target.closest("tr[data-run-id]");
    if (row) showRun(parseInt(row.dataset.runId, 10));
  });
  return { state, show: showRun };
}
