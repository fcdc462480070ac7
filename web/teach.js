// The Teach panel: start teaching a named route, stop it, and the distance and frames
// recorded so far. Owns no state: the server's mode enables the buttons.
import { api } from "./api.js";
import { $, fmt, show } from "./util.js";

/** hooks: `taught(routeId)` once a route has been recorded (after the routes reload). */
export function initTeach(hooks) {
  $("teach-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    try {
      const r = await api("POST", "api/teach/start", { name: $("teach-name").value });
      show("teach-message", "teaching route " + r.route_id + ": drive it now", false);
      $("teach-name").value = "";  // the next route gets a name of its own
      $("teach-name").blur();
    } catch (error) { show("teach-message", error.message, true); }
  });
  $("teach-stop").addEventListener("click", async () => {
    try {
      const r = await api("POST", "api/teach/stop");
      show("teach-message", `route ${r.route_id}: ${r.length_m.toFixed(1)} m, ${r.frames} frames. `
        + "Next: Select references for it (References), then Run.", false);
      await hooks.taught(r.route_id);
    } catch (error) { show("teach-message", error.message, true); }
  });

  function fromStatus(s) {
    $("teach-start").disabled = s.mode !== "idle";
    $("teach-stop").disabled = s.mode !== "teaching";
  }

  function fromTelemetry(t) {
    $("teach-distance").textContent = fmt(t.length_m, 1, " m");
    $("teach-frames").textContent = String(t.frames);
  }

  return { fromStatus, fromTelemetry };
}
