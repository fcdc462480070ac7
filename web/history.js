// The Run history table (`#runs-table`): the latest 30 runs with their metrics.
// Owns no state beyond its rows; `refresh()` returns the runs for the Run panel.
import { api } from "./api.js";
import { $, el, fmt, shortDate } from "./util.js";

const SHOWN_RUNS = 30;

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

/** Reload the table; the runs (newest first), or null if they could not be read. */
export async function refreshHistory() {
  let runs;
  try { runs = await api("GET", "api/runs"); } catch (error) { return null; }
  $("runs-table").querySelector("tbody").replaceChildren(...runs.slice(0, SHOWN_RUNS).map(runRow));
  return runs;
}
