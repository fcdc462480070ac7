// Teleop on the main thread: turns keys, the on-screen stick and a gamepad into a command and
// posts every change to the teleop worker (web/teleop-worker.js), which owns the socket and
// the 20 Hz sender. Every way of losing control (last key up, stick released or left, blur,
// page hidden, page closed) posts a release at once, so the worker sends the stop at once.
// Owns `state` (held inputs, holder, the server's limits) and `stats` (the worker's counts);
// reads the speed limit, the E-STOP latch and whether a run is active from their owners.
import { wsUrl } from "./api.js";
import { $ } from "./util.js";

const TURN_RATE = 0.8;          // rad/s at full turn input (keys / stick)
const GAMEPAD_DEADZONE = 0.12;
const INPUT_POLL_MS = 50;       // gamepad poll and worker heartbeat
const STICK_LEAVE = 1.15;       // stick radii: beyond this the finger has left the stick
const KEY_MAP = {
  w: "fwd", arrowup: "fwd", s: "back", arrowdown: "back",
  a: "left", arrowleft: "left", d: "right", arrowright: "right",
};
const ERROR_TEXT = {
  estop: "refused: E-STOP latched (release it first)",
  repeating: "refused: an autonomous run is active",
};

/** reads: `speed.limitMps`, `estop.latched`, `run.active` (state objects of their panels).
 * hooks: `onEstop()` (Esc), `onSpace()` (Space, after the release), `onEstopState(latched,
 * reason)` (the teleop socket reports the E-STOP). */
export function initTeleop({ speed, estop, run }, hooks) {
  const worker = new Worker("teleop-worker.js");
  const t = {
    operator: "operator-" + Math.random().toString(36).slice(2, 6),
    vMax: 0.75,                // the server's limits (from its hello)
    wMax: 1.2,
    keys: new Set(),
    stick: null,               // {x, y} in [-1, 1] while the on-screen stick is held
    padArmed: true,            // false after an E-STOP until LB is released
    last: { v: 0, w: 0, deadman: false },
    clientId: null,
    holder: undefined,         // undefined: not known yet; null: nobody
    socketOpen: false,
    notice: null,              // {text, bad} shown instead of the holder state (errors, revoked)
  };
  const stats = {
    sent: 0,                   // teleop messages sent (from the worker; for tests and the curious)
    sentMoving: 0,
    maxGapMs: 0,
    frozenStops: 0,
    releasedAtMs: undefined,   // wall-clock ms of the last release of every input
  };

  // ---------------------------------------------------------------- command and worker
  function limits() {
    return {
      v: Math.min(speed.limitMps, t.vMax),
      w: Math.min(TURN_RATE, t.wMax),
    };
  }

  function gamepadInput() {
    const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()) : [];
    const pad = pads.find((p) => p && p.mapping === "standard");
    if (!pad) { $("gamepad-state").textContent = "press any button"; return null; }
    const enabled = !!(pad.buttons[4] && pad.buttons[4].pressed);
    if (!enabled) t.padArmed = true;
    $("gamepad-state").textContent = enabled ? (t.padArmed ? "LB held" : "release LB") : "hold LB";
    if (!enabled || !t.padArmed) return null;
    const dz = (a) => (Math.abs(a) < GAMEPAD_DEADZONE ? 0
      : (a - Math.sign(a) * GAMEPAD_DEADZONE) / (1 - GAMEPAD_DEADZONE));
    return { fwd: -dz(pad.axes[1] || 0), turn: -dz(pad.axes[0] || 0) };
  }

  function currentCommand() {
    // {v, w, deadman}: deadman is true only while some input is actively held
    const lim = limits();
    const stop = { v: 0, w: 0, deadman: false };
    if (estop.latched || run.active) return stop;
    const pad = gamepadInput();
    if (pad) return { v: pad.fwd * lim.v, w: pad.turn * lim.w, deadman: true };
    if (t.stick) return { v: -t.stick.y * lim.v, w: -t.stick.x * lim.w, deadman: true };
    if (t.keys.size) {
      const k = t.keys;
      const fwd = (k.has("fwd") ? 1 : 0) - (k.has("back") ? 1 : 0);
      const turn = (k.has("left") ? 1 : 0) - (k.has("right") ? 1 : 0);
      return { v: fwd * lim.v, w: turn * lim.w, deadman: true };
    }
    return stop;
  }

  /** Post the current command to the worker if it changed (or `force`). */
  function update(force) {
    const cmd = currentCommand();
    const l = t.last;
    if (force || cmd.v !== l.v || cmd.w !== l.w || cmd.deadman !== l.deadman) {
      if (l.deadman && !cmd.deadman) stats.releasedAtMs = performance.timeOrigin + performance.now();
      worker.postMessage({ type: "input", ...cmd });
      t.last = cmd;
    }
    $("teleop-command").textContent = cmd.v.toFixed(2) + " m/s, " + cmd.w.toFixed(2) + " rad/s";
  }

  function releaseAll() {
    t.keys.clear();
    t.stick = null;
    resetKnob();
    update(true);
  }

  setInterval(() => { worker.postMessage({ type: "alive" }); update(false); }, INPUT_POLL_MS);

  // ---------------------------------------------------------------- keyboard
  function isTyping(event) {
    const target = event.target;
    return target && ["INPUT", "TEXTAREA", "SELECT"].includes(target.tagName);
  }
  document.addEventListener("keydown", (event) => {
    if (event.key === "Escape") { event.preventDefault(); hooks.onEstop(); return; }
    if (isTyping(event)) return;
    const key = event.key.toLowerCase();
    if (key === " ") { event.preventDefault(); releaseAll(); hooks.onSpace(); return; }
    if (KEY_MAP[key]) { event.preventDefault(); t.keys.add(KEY_MAP[key]); update(false); }
  });
  document.addEventListener("keyup", (event) => {
    const key = event.key.toLowerCase();
    if (KEY_MAP[key]) { t.keys.delete(KEY_MAP[key]); update(false); }
  });

  // ---------------------------------------------------------------- on-screen stick
  const stick = $("stick");
  const knob = $("stick-knob");
  function resetKnob() { knob.style.transform = "translate(-50%, -50%)"; }
  function stickRelease() { if (t.stick) { t.stick = null; resetKnob(); update(false); } }
  function stickMove(event) {
    const r = stick.getBoundingClientRect();
    let x = (event.clientX - r.left - r.width / 2) / (r.width / 2);
    let y = (event.clientY - r.top - r.height / 2) / (r.height / 2);
    const n = Math.hypot(x, y);
    if (n > STICK_LEAVE) { stickRelease(); return; }   // the finger left the stick
    if (n > 1) { x /= n; y /= n; }
    t.stick = { x, y };
    knob.style.transform = `translate(calc(-50% + ${x * r.width / 2}px), calc(-50% + ${y * r.height / 2}px))`;
    update(false);
  }
  stick.addEventListener("pointerdown", (e) => {
    if (estop.latched) return;
    stick.setPointerCapture(e.pointerId);
    stickMove(e);
  });
  stick.addEventListener("pointermove", (e) => { if (t.stick) stickMove(e); });
  for (const type of ["pointerup", "pointercancel", "lostpointercapture", "pointerleave"]) {
    stick.addEventListener(type, stickRelease);
  }

  // ---------------------------------------------------------------- losing the page
  window.addEventListener("blur", releaseAll);
  document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll(); });
  // closing the tab: the worker goes, and with it the socket (the server stops at close)
  window.addEventListener("pagehide", () => { releaseAll(); worker.terminate(); });
  // back from the back/forward cache: the worker is gone, start afresh
  window.addEventListener("pageshow", (event) => { if (event.persisted) location.reload(); });

  // ---------------------------------------------------------------- server messages
  function renderHolder() {
    const me = t.clientId;
    let text;
    let bad = false;
    let other = false;
    if (!t.socketOpen) text = "disconnected";
    else if (t.holder === undefined) text = "connecting…";
    else if (t.holder === null) text = "free (nobody drives)";
    else if (t.holder === me) text = "yours";
    else { text = "held by " + t.holder; other = true; }
    if (t.notice) { text = t.notice.text; bad = t.notice.bad; }
    const label = $("teleop-state");
    label.textContent = text;
    label.classList.toggle("bad", bad);
    label.dataset.ready = t.socketOpen && t.holder !== undefined ? "1" : "0";
    label.dataset.holder = t.holder === me && me ? "me" : (t.holder ? "other" : "none");
    $("teleop-takeover").hidden = !other || estop.latched;
  }

  function setNotice(text, bad, code) { t.notice = text ? { text, bad, code } : null; renderHolder(); }
  function clearNotice(codes) { if (t.notice && codes.includes(t.notice.code)) setNotice(null); }

  const handlers = {
    hello(msg) {
      t.clientId = msg.client_id;
      t.holder = msg.holder === undefined ? null : msg.holder;
      if (msg.limits) {
        t.vMax = msg.limits.v_mps;
        t.wMax = msg.limits.w_radps;
      }
      if (msg.estop !== undefined) hooks.onEstopState(!!msg.estop, null);
      setNotice(null);
    },
    ack(msg) {
      t.holder = t.clientId;
      setNotice((msg.v || msg.w) ? "yours (driving)" : null, false);
    },
    busy(msg) { t.holder = msg.holder; clearNotice(["refused", "repeating", "estop"]); renderHolder(); },
    holder(msg) { t.holder = msg.holder; setNotice(null); },
    revoked(msg) {
      t.holder = msg.holder === undefined ? null : msg.holder;
      releaseAll();
      // taken by another page: a warning; lapsed after silence (nobody took it): a note
      // that nothing is wrong and how to drive again
      const text = msg.holder
        ? "taken over by " + msg.holder + (msg.reason ? " (" + msg.reason + ")" : "")
        : "let go: " + (msg.reason || "idle") + ", the robot is stopped; press a drive key to drive again";
      setNotice(text, Boolean(msg.holder), "revoked");
    },
    error(msg) {
      setNotice(ERROR_TEXT[msg.code] || ("refused: " + (msg.detail || msg.code)), true, msg.code);
    },
    estop(msg) { releaseAll(); hooks.onEstopState(true, msg.detail || null); },
    estop_released() { hooks.onEstopState(false, null); setNotice(null); },
  };

  worker.onmessage = (event) => {
    const m = event.data;
    if (m.type === "server") {
      const handle = handlers[m.msg.type];
      if (handle) handle(m.msg);
    } else if (m.type === "socket") {
      t.socketOpen = m.open;
      if (!m.open) {
        t.holder = undefined;
        setNotice("disconnected (" + m.code + "): reconnecting", true);
      } else {
        setNotice(null);
      }
    } else if (m.type === "stats") {
      stats.sent = m.sent;
      stats.sentMoving = m.sentMoving;
      stats.maxGapMs = m.maxGapMs;
      stats.frozenStops = m.frozenStops;
    }
  };
  worker.postMessage({
    type: "connect",
    url: wsUrl("/ws/teleop?name=" + encodeURIComponent(t.operator)),
  });

  $("teleop-takeover").addEventListener("click", () => {
    if (!confirm("Take over teleop from " + t.holder + "? They will be told.")) return;
    worker.postMessage({ type: "takeover" });
  });

  return {
    state: t,
    stats,
    releaseAll,
    /** The operator drives by hand right now (some input is held). */
    driving() { return t.last.deadman; },
    /** E-STOP latched or released: inputs are dropped; a held gamepad must re-arm. */
    estopChanged(latched) {
      if (latched) { t.padArmed = false; releaseAll(); }
      renderHolder();
    },
    /** The server's status says a run started or ended; clears a stale "run active" refusal. */
    runChanged() {
      if (!run.active) clearNotice(["repeating", "refused"]);
      update(true);
    },
    estopCleared() { clearNotice(["estop"]); },
    /** The holder as the status (10 Hz) reports it: keeps a watching page up to date. */
    holderFromStatus(holder) {
      if (!t.socketOpen || holder === undefined || holder === t.holder) return;
      t.holder = holder;
      renderHolder();
    },
  };
}
