// The status header (mode, link, battery, camera, localisation, last stop, teleop holder,
// hardware and version) and the robot's pose in the Drive panel, from `GET /api/status`
// every 2 s and from telemetry. Owns `state` = {mode, hardware, viserPath}; every other
// panel gets the status through `onStatus` (after the header) and `onRefresh`.
import { api } from "./api.js";
import { $, fmt, wrapDeg } from "./util.js";

const REFRESH_MS = 2000;

/** hooks: `onStatus(s)` for every status (REST or telemetry), `onRefresh(state)` after
 * each REST status (hardware, live-view path), `me()` this page's teleop client id (the
 * header says "you" when this page drives). */
export function initStatus(hooks) {
  const state = { mode: "idle", hardware: null, viserPath: null };

  function apply(s) {
    state.mode = s.mode;
    $("status-mode").textContent = s.mode;
    $("status-link").textContent = s.link_ok ? "link ok" : "NO LINK";
    $("status-link").classList.toggle("bad", !s.link_ok);
    const robot = s.robot || {};
    $("status-battery").textContent = fmt(robot.battery_v, 1, " V");
    $("status-camera").textContent = fmt(s.camera_fps, 1, " Hz");
    $("status-loc").textContent = fmt(s.localisation_confidence, 2, "");
    setText("status-stop", s.last_stop_reason || "none");
    const holder = s.teleop_holder;
    setText("status-holder", !holder ? "free" : (holder === hooks.me() ? "you" : holder));
    $("status-holder").title = holder || "";
    hooks.onStatus(s);
    if (robot.theta_deg !== undefined) {
      $("robot-pose").textContent =
        `${fmt(robot.x_m, 2)}, ${fmt(robot.y_m, 2)} m, ${fmt(wrapDeg(robot.theta_deg), 1, "°")}`;
    }
  }

  async function refresh() {
    try {
      const s = await api("GET", "api/status");
      state.hardware = s.hardware;
      $("status-hardware").textContent = s.hardware;
      $("status-version").textContent = s.version;
      apply(s);
      state.viserPath = s.viser_path;
      hooks.onRefresh(state);
    } catch (error) {
      $("status-mode").textContent = "unreachable";
    }
  }

  function start() {
    refresh();
    setInterval(refresh, REFRESH_MS);
  }

  return { state, apply, refresh, start };
}

/** A text that may be long: full text in the tooltip, ellipsis in the header. */
function setText(id, text) {
  $(id).textContent = text;
  $(id).title = text;
}
