// Simulator controls: "Put robot at route start" (`#sim-to-start`, shown on sim hardware
// only). Owns `state` = {routeId}: the route the operator last chose (ran, taught or picked
// in Reference selection), else the route selected there.
import { api } from "./api.js";
import { $ } from "./util.js";
import { hint, say } from "./messages.js";

/** `selectedRoute()`: the id picked in Reference selection, or null. */
export function initSim({ selectedRoute }) {
  const state = { routeId: null };
  const button = $("sim-to-start");

  function routeId() {
    return state.routeId !== null ? state.routeId : selectedRoute();
  }

  function update() {
    const id = routeId();
    button.textContent = "Put robot at route start" + (id !== null ? ` (route ${id})` : "");
    button.disabled = id === null;
  }

  function choose(id) {
    state.routeId = id;
    update();
  }

  function setHardware(hardware) { button.hidden = hardware !== "sim"; }

  button.addEventListener("click", async () => {
    const id = routeId();
    if (id === null) return;
    try {
      await api("POST", "api/sim/to_route_start", { route_id: id });
      say(`robot placed at the start of route ${id}`, false);
      hint("");
    } catch (error) { say(error.message, true); }
  });

  return { state, update, choose, setHardware };
}
