// E-STOP: the header button (also Esc, via teleop), the latched banner and its release.
// Owns `state` = {latched, reason}; teleop reads `latched` to drop its inputs.
import { api } from "./api.js";
import { $ } from "./util.js";
import { say } from "./messages.js";

/** The reason the console gives with its E-STOP. */
const PRESSED = "pressed on the console";

/** The banner's words for the latch's reason: the server reports "e-stop: <reason>" (and
 * "e-stop: operator" until the E-STOP's body is read); the banner already says E-STOP. */
export function latchText(reason) {
  return (reason || "").replace(/^e-stop:\s*/i, "") || "pressed";
}

/** hooks: `beforeEstop()` (release teleop at once), `latchChanged(latched)`, `cleared()`
 * (the latch is off, whether or not it changed) and `afterEstop()` (refresh the status). */
export function initEstop(hooks) {
  const state = { latched: false, reason: null };

  async function estop() {
    hooks.beforeEstop();
    set(true, PRESSED);
    try {
      await api("POST", "api/estop", { reason: PRESSED });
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
    $("estop-reason").textContent = latched ? latchText(state.reason) : "";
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
