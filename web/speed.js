// The teleop speed-limit slider (`#speed-limit`), kept in step with the server's limit.
// Owns `state` = {limitMps, editedMs}; teleop reads `limitMps`.
import { api } from "./api.js";
import { $ } from "./util.js";
import { say } from "./messages.js";

const EDIT_HOLD_MS = 1500;   // the status does not move the slider this soon after the operator

export function initSpeedLimit() {
  const state = { limitMps: 0.4, editedMs: -Infinity };
  const slider = $("speed-limit");

  function showLimit(mps) {
    state.limitMps = mps;
    if (mps > parseFloat(slider.max)) slider.max = String(mps);
    slider.value = String(mps);
    $("speed-limit-value").textContent = mps.toFixed(2) + " m/s";
  }

  slider.addEventListener("input", () => {
    state.editedMs = performance.now();
    state.limitMps = parseFloat(slider.value);
    $("speed-limit-value").textContent = state.limitMps.toFixed(2) + " m/s";
  });
  slider.addEventListener("change", async () => {
    state.editedMs = performance.now();
    try {
      const r = await api("PUT", "api/speed_limit", { max_speed_mps: parseFloat(slider.value) });
      showLimit(r.max_speed_mps);
    } catch (error) { say("speed limit: " + error.message, true); }
  });

  function fromStatus(s) {
    if (s.speed_limit_mps !== undefined && s.speed_limit_mps !== null &&
        performance.now() - state.editedMs > EDIT_HOLD_MS) showLimit(s.speed_limit_mps);
  }

  return { state, fromStatus };
}
