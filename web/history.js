// The Run history table (`#runs-table`): the latest 30 runs with their metrics.
// Owns no state beyond its rows; `refresh()` returns the runs for the Run panel.
import { api } from "./api.js";
import { $, el, fmt, shortDate } from "./util.js";

const SHOWN_RUNS = 30;

const pair = (x) => (!x || x.avg === undefined || x.avg === null ? "–" : `${fmt(x.avg, 1)} / ${fmt(x.max, 1)}`);

/** Worst lateral error anywhere on the route (every step), when the server measured it:
 * `metrics.lateral_all_cm = {max, avg, p95, skipped_start_m}` (records before it:
 * `lateral_route_cm = {max, avg}`, or `max_lateral_anywhere_cm`). */
function routeLateralCell(m) {
  const route = m.lateral_all_cm || m.lateral_route_cm;
  if (route && route.max !== undefined && route.max !== null) {
    const exit = m.turn_exit_cm && m.turn_exit_cm.max !== null && m.turn_exit_cm.max !== undefined
      ? `; turn exits max ${fmt(m.turn_exit_cm.max, 1)} cm` : "";
    const skipped = route.skipped_start_m ? `; first ${fmt(route.skipped_start_m, 0)} m left out (started off the path)` : "";
    const p95 = route.p95 !== undefined && route.p95 !== null ? `, p95 ${fmt(route.p95, 1)}` : "";
    return el("td", { class: "run-lateral-route",
      title: `over every step: avg ${fmt(route.avg, 1)}${p95} cm${exit}${skipped}` }, fmt(route.max, 1));
  }
  return el("td", { class: "run-lateral-route" }, fmt(m.max_lateral_anywhere_cm, 1));
}

function runRow(r) {
  const m = r.metrics || {};
  const tr = el("tr", { "data-run-id": r.id });
  const result = r.state + (r.stop_reason ? ": " + r.stop_reason : "");
  tr.append(el("td", {}, String(r.id)), el("td", {}, String(r.route_id)),
    el("td", { class: "run-method", title: r.direction === "reverse" ? "driven in reverse" : "driven forward" },
      (r.method === "matsumoto" ? "mats." : r.method) + (r.direction === "reverse" ? " rev" : "")),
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

/** Reload the table; the runs (newest first), or null if they could not be read. */
export async function refreshHistory() {
  let runs;
  try { runs = await api("GET", "api/runs"); } catch (error) { return null; }
  $("runs-table").querySelector("tbody").replaceChildren(...runs.slice(0, SHOWN_RUNS).map(runRow));
  return runs;
}
