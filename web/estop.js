// E-STOP: the header button (also Esc, via teleop), the latched banner and its release.
// Owns `state` = {latched, reason}; teleop reads `latched` to drop its inputs.
import { api } from "./api.js";
import { $ } from "./util.js";
import { say } from "./messages.js";

/** hooks: `beforeEstop()` (release teleop at once), `latchChanged(latched)`, `cleared()`
 * (the latch is off, whether or not it changed) and `afterEstop()` (refresh the status). */
export function initEstop(hooks) {
  const state = { latched: false, reason: null };

  async function estop() {
    hooks.beforeEstop();
    set(true, "operator e-stop");
    try {
      await api("POST", "api/estop", { reason: "operator e-stop" });
      say("E-STOP sent", false);
      hooks.afterEstop();
    } catch (error) {
      say("E-STOP failed: " + error.message, true);
    }
  }

  async function release() {
    try {
      await api("POST", "api/estop/release");
      set(false, null);
      say("E-STOP released", false);
    } catch (error) {
      say("release failed: " + error.message, true);
    }
  }

  /** Show (or clear) the latched E-STOP: banner, release button, teleop inputs dropped. */
  function set(latched, reason) {
    const changed = latched !== state.latched;
    state.latched = latched;
    if (reason) state.reason = reason;
    document.body.classList.toggle("estopped", latched);
    $("estop-banner").hidden = !latched;
    $("estop-reason").textContent = latched ? (state.reason || "operator") : "";
    if (changed) hooks.latchChanged(latched);
    if (!latched) hooks.cleared();
  }

  /** The latch as the status reports it (a server without a latching E-STOP has none). */
  function fromStatus(s) {
    if (s.estop !== undefined) set(!!s.estop, s.estop_reason || null);
    else if (state.latched) set(false, null);
  }

  $("estop").addEventListener("click", estop);
  $("estop-release").addEventListener("click", release);
  return { state, estop, set, fromStatus };
}
