// The Run panel: progress, state, θδ and speed of the run shown, "Stop run", the method and
// starting a run. Owns `state` = {active, activeRunId, run}: whether the status calls a run
// active (teleop reads `active`), its id, and the run shown (RunPublic-like).
import { api } from "./api.js";
import { $, fmt, wrapDeg } from "./util.js";
import { hint, say } from "./messages.js";

const POLL_MS = 500;

/** hooks: `activeChanged()` (a run started or ended), `routeChosen(routeId)` (a run was
 * asked for), `refreshHistory()` (returns the runs, newest first, or null),
 * `located(routeId, answer)` (a localise answer: the map draws the robot there). */
export function initRun(hooks) {
  const state = { active: false, activeRunId: null, run: null };
  const loading = new Set();

  /** The status says whether a run is active (here or from another page). */
  function fromStatus(s) {
    const active = s.mode === "repeating" && s.active_run_id !== undefined && s.active_run_id !== null;
    $("run-stop").disabled = !active;
    if (active && s.active_run_id !== state.activeRunId) {
      state.activeRunId = s.active_run_id;   // a run started (here or from another page)
      load(s.active_run_id);
    }
    if (active !== state.active) {
      state.active = active;
      hooks.activeChanged();
      if (!active && state.activeRunId !== null) load(state.activeRunId);
    }
    const robot = s.robot || {};
    if (robot.v_mps !== undefined) $("run-speed").textContent = fmt(robot.v_mps, 2, " m/s");
  }

  /** Telemetry's `run` topic is a hint: only a run the status calls active is trusted as
   * running; anything else is read from `GET /api/runs/{id}` (a fresh page may get the last
   * snapshot of a run that has long finished). */
  function fromTelemetry(run) {
    const id = run.id !== undefined ? run.id : run.run_id;
    if (run.state === "running" && !(state.active && id === state.activeRunId)) {
      if (id !== undefined && id !== null) load(id);
      return;
    }
    render({ ...run, id });
  }

  function fromNav(nav) {
    const d = (nav && nav.diagnostics) || {};
    if (d.theta_delta_rad !== undefined && d.theta_delta_rad !== null) {
      $("run-theta").textContent = fmt(wrapDeg(d.theta_delta_rad * 180 / Math.PI), 1, "°");
    }
    if (nav && nav.progress !== undefined && state.active && state.run &&
        state.run.state === "running") {
      renderProgress(nav.progress);
    }
  }

  async function load(runId) {
    if (loading.has(runId)) return;
    loading.add(runId);
    try { render(await api("GET", "api/runs/" + runId)); } catch (e) { /* keep what is shown */ }
    finally { loading.delete(runId); }
  }

  function renderProgress(progress) {
    const p = Math.max(0, Math.min(1, progress || 0));
    $("run-progress").value = p;
    $("run-progress-text").textContent = Math.round(p * 100) + " %";
  }

  function render(run) {
    if (!run) return;
    const id = run.id !== undefined ? run.id : run.run_id;
    const shown = state.run;
    // a late "running" snapshot must not overwrite the final state of the same run
    if (shown && shown.id === id && shown.state !== "running" && run.state === "running") return;
    state.run = { ...run, id };
    // a completed run reached the end of the route: show it as 100 %
    renderProgress(run.state === "completed" ? 1 : run.progress);
    const turning = run.metrics && run.metrics.turning_deg_left !== undefined
      ? ` (turning on the spot, ${Math.round(Math.abs(run.metrics.turning_deg_left))}° to go)` : "";
    const way = run.direction === "reverse" ? " reverse" : "";
    $("run-state").textContent = `#${id} ${run.state}${way}` + turning +
      (run.stop_reason ? ` (${run.stop_reason})` : "");
    $("run-state").dataset.state = run.state;
    if (!shown || shown.id !== id || shown.state !== run.state) {
      if (run.state !== "running") refreshHistory();
    }
    // the run shown here ended: the message says how (not still "run N started")
    if (shown && shown.id === id && shown.state === "running" && run.state !== "running") {
      say(endText({ ...run, id }), run.state === "stopped" && run.stop_code !== "stopped by operator");
    }
  }

  /** How a run ended, for the run message. */
  function endText(run) {
    const way = run.direction === "reverse" ? " (reverse)" : "";
    if (run.state === "completed") return `run ${run.id}${way} completed`;
    return `run ${run.id}${way} stopped at ${Math.round(100 * (run.progress || 0))} %` +
      (run.stop_reason ? ": " + run.stop_reason : "");
  }

  /** The history table, and on a fresh page (no run shown yet) the latest run. */
  async function refreshHistory() {
    const runs = await hooks.refreshHistory();
    if (runs && state.run === null && runs.length) render(runs[0]);
  }

  async function poll() {
    // Telemetry pushes progress; this poll is the fallback and fetches final metrics.
    if (state.activeRunId === null) return;
    await load(state.activeRunId);
    if (state.run && state.run.state === "running") setTimeout(poll, POLL_MS);
  }

  /** Where the robot is on the route (`POST /api/routes/{id}/localise`), said in the run
   * message (with the hint when a run could not start there); the found text or null. */
  async function locate(routeId, { quiet = false } = {}) {
    if (state.active) return null;
    let r;
    try { r = await api("POST", `api/routes/${routeId}/localise`); }
    catch (error) {  // 409: nothing to localise against yet (no references): not a fault
      if (!quiet) say("where is the robot? " + error.message, error.status !== 409);
      return null;
    }
    const found = foundText(r);
    say(locateText(r), !r.can_start);
    hint(r.hint);
    hooks.located(routeId, r);
    return found;
  }

  async function start(routeId) {
    hooks.routeChosen(routeId);
    hint("");
    try {
      const r = await api("POST", "api/runs", {
        route_id: routeId, method: $("run-method").value, direction: $("run-direction").value });
      state.activeRunId = r.run_id;
      render({ id: r.run_id, state: "running", progress: 0, stop_reason: null });
      say(`run ${r.run_id} started (${startText(r)})` + (r.notice ? ": " + r.notice : ""), false);
      poll();
    } catch (error) {
      say("run refused: " + error.message, true);
      hint(error.hint);
    }
  }

  /** Stop the active run, if any; true when a stop was asked for. */
  async function stop() {
    if (state.activeRunId === null) return false;
    try { render(await api("POST", `api/runs/${state.activeRunId}/stop`)); }
    catch (error) { say(error.message, true); return false; }
    return true;
  }

  /** Space: stop the autonomous run if one is active (teleop has already been released). */
  async function spaceStop() {
    if (!state.active || state.activeRunId === null) return;
    if (await stop()) say("run stopped (Space)", false);
  }

  $("run-stop").addEventListener("click", stop);
  return { state, fromStatus, fromTelemetry, fromNav, refreshHistory, start, spaceStop, locate };
}

/** "found at 12.3 m, heading +4°" (forward), "reverse, 12.3 m from the route's end, ..."
 * and ", turning 180° on the spot first" from a started run. */
export function startText(r) {
  const reverse = r.direction === "reverse";
  const parts = reverse ? ["reverse"] : [];
  if (r.start_distance_m !== null && r.start_distance_m !== undefined) {
    const sign = (r.start_heading_deg || 0) >= 0 ? "+" : "";
    const d = r.start_distance_m.toFixed(1);
    parts.push((reverse ? `${d} m from the route's end` : `found at ${d} m`) +
      `, heading ${sign}${Math.round(r.start_heading_deg || 0)}°`);
  }
  if (r.turn_deg) parts.push(`turning ${Math.round(Math.abs(r.turn_deg))}° on the spot first`);
  return parts.join(", ") || "forward";
}

/** The run message for a localise answer, each fact said once: beside the path, the page's
 * own sentence (the server's detail repeats it); off the route, the server's detail (where
 * the best matches were) when it gave one; else `foundText`. */
export function locateText(r) {
  if (!r.on_route && !r.beside_path && r.detail) return r.detail;
  return foundText(r);
}

/** "found at 12.3 m, heading +4°" (or "not on the route ...") from a localise answer. */
export function foundText(r) {
  if (r.beside_path) {
    const side = r.parallax_deg > 0 ? "left" : "right";
    return `beside the route: at ${r.distance_m.toFixed(1)} m but to the ${side} of the taught path`;
  }
  if (!r.on_route) return `not on the route (best match ${r.peak.toFixed(2)})`;
  const sign = r.heading_deg >= 0 ? "+" : "";
  const facing = r.direction === "reverse" ? ", facing back along the route" : "";
  const spread = r.spread_m > 0 ? ` (somewhere within ±${r.spread_m.toFixed(1)} m: the view is alike there)` : "";
  return `found at ${r.distance_m.toFixed(1)} m${spread}, heading ${sign}${Math.round(r.heading_deg)}°${facing}`;
}
