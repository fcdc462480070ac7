// The Trajectory panel's experience control (`#experience-row`): keep the run shown as an
// experience of its route (issue 18: later runs also match its images), or drop the one
// kept from it. Owns `state` = {runId, busy}: the run the control is for, and the run whose
// keep or drop is under way (null when none; one at a time).
import { api } from "./api.js";
import { $, show } from "./util.js";

/** Why a run cannot be kept, or null when it can (the server says the rest: steps dropped,
 * too little of the route, the robot under way). */
function notKeepable(run) {
  if (run.state !== "completed") return "only a completed run can be kept as an experience";
  if (run.direction === "reverse") return "experiences are kept from forward runs";
  return null;
}

export function initExperience() {
  const state = { runId: null, busy: null };
  const keep = $("experience-keep"), drop = $("experience-drop");
  const shown = new Map();  // run id -> its last record and message, for re-picks

  function render(run, message, isError) {
    shown.set(run.id, { run, message, isError });
    if (state.runId !== run.id) return;  // another run is shown: kept for when it is picked
    const why = notKeepable(run);
    keep.hidden = run.kept_as !== null || why !== null;
    drop.hidden = run.kept_as === null;
    keep.disabled = drop.disabled = state.busy !== null;
    const text = message || (run.kept_as !== null
      ? `kept as experience #${run.kept_as} of route ${run.route_id}` : why || "");
    show("experience-message", text, !!isError);
    if (document.activeElement === keep && keep.hidden && !drop.hidden) drop.focus();
    if (document.activeElement === drop && drop.hidden && !keep.hidden) keep.focus();
  }

  let busyText = "";

  async function showRun(runId) {
    state.runId = runId;
    const last = shown.get(runId);
    if (last) render(last.run, last.message, last.isError);  // at once, then afresh
    else { keep.hidden = drop.hidden = true; show("experience-message", "", false); }
    if (state.busy === runId) {  // its keep or drop renders it when it ends
      keep.disabled = drop.disabled = true;
      show("experience-message", busyText, false);
      return;
    }
    try {
      const fresh = await api("GET", `api/runs/${runId}`);
      // the last outcome stays shown while it still holds (nobody kept or dropped since)
      const holds = last && last.run.kept_as === fresh.kept_as && last.run.state === fresh.state;
      render(fresh, holds ? last.message : null, holds ? last.isError : false);
    }
    catch (error) { if (state.runId === runId) show("experience-message", error.message, true); }
  }

  /** One keep or drop of the run shown: the buttons are disabled before anything is
   * awaited (a double click sends one request), and the outcome is rendered for that run,
   * or kept for it while another run is shown (whose buttons are enabled again). */
  async function act(doIt, text) {
    if (state.busy !== null || state.runId === null) return;
    const runId = state.runId;
    state.busy = runId;
    busyText = text;
    keep.disabled = drop.disabled = true;
    show("experience-message", text, false);
    let run = null, message = null, isError = false;
    try {
      run = await api("GET", `api/runs/${runId}`);
      message = await doIt(run);
      if (message === null) message = shown.has(runId) ? shown.get(runId).message : null;
    } catch (error) { message = error.message; isError = true; }
    state.busy = null;
    try { run = await api("GET", `api/runs/${runId}`); } catch (error) { /* keep the last */ }
    if (run) render(run, message, isError);
    else if (state.runId === runId) show("experience-message", message, isError);
    if (state.runId !== runId && shown.has(state.runId)) {  // the run shown meanwhile
      const other = shown.get(state.runId);
      render(other.run, other.message, other.isError);
    }
  }

  keep.addEventListener("click", () => act(async (run) => {
    const e = await api("POST", `api/routes/${run.route_id}/experiences`, { run_id: run.id });
    return `kept as experience #${e.id} of route ${e.route_id}: ${e.count} places, ` +
      `${(e.bytes / 1024).toFixed(0)} KiB`;
  }, "keeping… (seconds: each place is matched by image)"));

  drop.addEventListener("click", () => act(async (run) => {
    if (run.kept_as === null) return null;
    if (!confirm(`Drop experience #${run.kept_as} of route ${run.route_id}? Later runs no longer match run ${run.id}'s images.`)) return null;
    await api("DELETE", `api/routes/${run.route_id}/experiences/${run.kept_as}`);
    return `experience #${run.kept_as} dropped`;
  }, "dropping…"));

  return { state, show: showRun };
}
