// Retrace operator console. Plain browser JavaScript (ES modules): no build step.
// REST for discrete actions, WS /ws/teleop for driving (from a Web Worker, see teleop.js),
// WS /ws/telemetry for live state. Every path that loses control sends a stop.
//
// This module only wires the panels together and starts them; each module owns its state
// and is handed what it reads from the others. `window.retrace` is a read-only window onto
// that state for tests and the curious.
import { initEstop } from "./estop.js";
import { initExperience } from "./experience.js";
import { refreshHistory } from "./history.js";
import { initImport } from "./import.js";
import { initMap } from "./map.js";
import { initRoutes } from "./routes.js";
import { initRun } from "./run.js";
import { initSim } from "./sim.js";
import { initSpeedLimit } from "./speed.js";
import { initStatus } from "./status.js";
import { initTeach } from "./teach.js";
import { connectTelemetry } from "./telemetry.js";
import { initTeleop } from "./teleop.js";
import { initTrajectory } from "./trajectory.js";
import { initView } from "./view.js";

// The hooks below call into modules built after them; none is called before the start.
const speed = initSpeedLimit();
const estop = initEstop({
  beforeEstop: () => teleop.releaseAll(),
  latchChanged: (latched) => teleop.estopChanged(latched),
  cleared: () => teleop.estopCleared(),
  afterEstop: () => status.refresh(),
});
const routes = initRoutes({
  run: (routeId) => run.start(routeId),
  picked: (routeId) => { sim.choose(routeId); run.locate(routeId); },
  deleted: () => { run.refreshHistory(); map.refresh(); },
  listed: () => { sim.update(); map.refresh(); },
});
const sim = initSim({ selectedRoute: () => routes.selected() });
const map = initMap();
const run = initRun({
  activeChanged: () => teleop.runChanged(),
  routeChosen: (routeId) => sim.choose(routeId),
  refreshHistory,
  located: (routeId, r) => map.fromLocalise(routeId, r),
});
const teach = initTeach({
  async taught(routeId) {
    await routes.refresh();
    routes.pick(routeId);
    sim.choose(routeId);
  },
});
const experience = initExperience();
const trajectory = initTrajectory({ picked: (runId) => experience.show(runId) });
initImport({
  async imported(routeId) {
    await routes.refresh();
    routes.pick(routeId);
  },
});
const view = initView({
  viserPath: () => status.state.viserPath,
  driving: () => teleop.driving(),
});
const teleop = initTeleop({ speed: speed.state, estop: estop.state, run: run.state }, {
  onEstop: estop.estop,
  onSpace: run.spaceStop,
  onEstopState: estop.set,
});
const status = initStatus({
  me: () => teleop.state.clientId,
  onStatus(s) {
    teleop.holderFromStatus(s.teleop_holder);
    teach.fromStatus(s);
    estop.fromStatus(s);
    speed.fromStatus(s);
    run.fromStatus(s);
    map.fromStatus(s);
  },
  onRefresh(st) {
    sim.setHardware(st.hardware);
    view.apply();
  },
});

const debug = {
  status: status.state, estop: estop.state, speed: speed.state, run: run.state,
  sim: sim.state, teleop: teleop.state, view: view.state, trajectory: trajectory.state,
  map: map.state, experience: experience.state,
};
for (const key of Object.keys(teleop.stats)) {
  Object.defineProperty(debug, key, { get: () => teleop.stats[key], enumerable: true });
}
window.retrace = Object.freeze(debug);

status.start();
routes.refresh();
run.refreshHistory();
connectTelemetry({
  status: status.apply,
  teach: teach.fromTelemetry,
  run: run.fromTelemetry,
  nav(n) { run.fromNav(n); map.fromNav(n); },
});
