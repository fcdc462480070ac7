// The Trajectory panel's experience control (`#experience-row`): keep the run shown as an
// experience of its route (issue 18: later runs also match its images), or drop the one
// kept from it. Owns `state` = {runId, busy}: the run the control is for, and whether a
// request is under way.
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
  const state = { runId: null, busy: false };
  const keep = $("experience-keep"), drop = $("experience-drop");

  function render(run, message, isError) {
    if (state.runId !== run.id) return;  // another run was picked meanwhile
    const why = notKeepable(run);
    keep.hidden = run.kept_as !== null || why !== null;
    drop.hidden = run.kept_as === null;
    keep.disabled = drop.disabled = state.busy;
    const text = message || (run.kept_as !== null
      ? `kept as experience #${run.kept_as} of route ${run.route_id}` : why || "");
    show("experience-message", text, !!isError);
  }

  async function showRun(runId) {
    state.runId = runId;
    keep.hidden = drop.hidden = true;
    show("experience-message", "", false);
    try { render(await api("GET", `api/runs/${runId}`)); }
    catch (error) { if (state.runId === runId) show("experience-message", error.message, true); }
  }

  async function act(run, doIt, busyText) {
    state.busy = true;
    render(run, busyText, false);
    let message = null, isError = false;
    try { message = await doIt(); } catch (error) { message = error.message; isError = true; }
    state.busy = false;
    let fresh = run;
    try { fresh = await api("GET", `api/runs/${run.id}`); } catch (error) { /* keep `run` */ }
    render(fresh, message, isError);
  }

  keep.addEventListener("click", async () => {
    if (state.busy || state.runId === null) return;
    const run = await api("GET", `api/runs/${state.runId}`).catch(() => null);
    if (!run) return;
    await act(run, async () => {
      const e = await api("POST", `api/routes/${run.route_id}/experiences`, { run_id: run.id });
      return `kept as experience #${e.id} of route ${e.route_id}: ${e.count} places, ` +
        `${(e.bytes / 1024).toFixed(0)} KiB`;
    }, "keeping… (seconds: each place is matched by image)");
  });

  drop.addEventListener("click", async () => {
    if (state.busy || state.runId === null) return;
    const run = await api("GET", `api/runs/${state.runId}`).catch(() => null);
    if (!run || run.kept_as === null) return;
    if (!confirm(`Drop experience #${run.kept_as} of route ${run.route_id}? Later runs no longer match run ${run.id}'s images.`)) return;
    await act(run, async () => {
      await api("DELETE", `api/routes/${run.route_id}/experiences/${run.kept_as}`);
      return `experience #${run.kept_as} dropped`;
    }, "dropping…");
  });

  return { state, show: showRun };
}
