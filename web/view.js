// The embedded 3-D live view (viser, same origin, in an iframe): on/off toggle, keyboard
// focus, and a frame-rate governor that keeps the page responsive without a GPU.
//
// The iframe shares the page's main thread. A monitor measures how late a 100 ms timer fires
// on that thread; when it runs late while the operator drives by hand, the view's
// requestAnimationFrame is capped to 1 frame/s at once (see `nextStep`), and the cap is
// lifted again step by step once the thread keeps up, or when driving ends.
// Owns `state` (the governor: lag, step); reads the live-view path and whether the operator
// drives through the functions it is given.
import { $ } from "./util.js";

const MONITOR_MS = 100;
const LATE_MS = 40;               // smoothed lateness that slows the view while driving
const RELAXED_MS = 10;            // lateness below which it may speed up again
const CALM_TICKS = 30;            // monitor ticks (3 s) of calm per step faster
const DRIVE_HOLD_MS = 3000;       // "driving" lasts this long after the last input
const FRAME_STEPS_MS = [0, 50, 100, 200, 500, 1000];

/** The governor's next frame-rate step. Only while the operator drives by hand (and for a
 * few seconds after): any lag caps the view at once to the slowest step, and 3 s without lag
 * lift the cap by one step. When nobody drives the view runs at its best (capped, it lowers
 * its own resolution: viser adapts to the frame rate). */
function nextStep(gov, driving) {
  if (!driving) { gov.calm = 0; return 0; }
  const slowest = FRAME_STEPS_MS.length - 1;
  if (gov.lagMs > LATE_MS) { gov.calm = 0; return slowest; }
  gov.calm = gov.lagMs < RELAXED_MS ? gov.calm + 1 : 0;
  if (gov.step === 0 || gov.calm < CALM_TICKS) return gov.step;
  gov.calm = 0;
  return gov.step - 1;
}

/** `viserPath()`: the live view's path from the status, or null; `driving()`: the operator
 * drives by hand right now. */
export function initView({ viserPath, driving }) {
  const frame = $("viser");
  const gov = { lagMs: 0, step: 0, calm: 0, worstLagMs: 0 };

  // ---------------------------------------------------------------- toggle
  const param = new URLSearchParams(location.search).get("view");
  const stored = localStorage.getItem("retrace.view");
  $("view-toggle").checked = param !== null ? param !== "0" : stored !== "0";
  $("view-toggle").addEventListener("change", () => {
    localStorage.setItem("retrace.view", $("view-toggle").checked ? "1" : "0");
    apply();
  });

  function apply() {
    const path = viserPath();
    const want = $("view-toggle").checked && path ? path : "about:blank";
    if (frame.getAttribute("src") !== want) frame.setAttribute("src", want);
    frame.hidden = want === "about:blank";
  }

  // ---------------------------------------------------------------- focus
  let pointerOverView = false;
  function focusPage() { $("controls").focus({ preventScroll: true }); updateFocus(); }
  function updateFocus() {
    const inView = document.activeElement === frame;
    $("status-focus").textContent = inView ? "3-D view" : (document.hasFocus() ? "teleop" : "none");
  }
  frame.addEventListener("pointerenter", () => { pointerOverView = true; });
  frame.addEventListener("pointerleave", () => { pointerOverView = false; });
  window.addEventListener("blur", () => {
    updateFocus();
    // viser focuses itself when it loads: take the keys back unless the operator clicked
    // into the view (the pointer is over it)
    setTimeout(() => { if (document.activeElement === frame && !pointerOverView) focusPage(); }, 0);
  });
  window.addEventListener("focus", updateFocus);
  setInterval(updateFocus, 500);

  // ---------------------------------------------------------------- frame-rate governor
  function patchAnimationFrames() {
    let win;
    try { win = frame.contentWindow; } catch (e) { return; }
    if (!win || win.__retraceGoverned) return;
    const raf = win.requestAnimationFrame.bind(win);
    win.requestAnimationFrame = (callback) => {
      const wait = FRAME_STEPS_MS[gov.step];
      if (!wait) return raf(callback);
      return win.setTimeout(() => raf(callback), wait);
    };
    win.__retraceGoverned = true;
  }
  frame.addEventListener("load", () => {
    patchAnimationFrames();
    if (!pointerOverView) focusPage();
  });

  let expected = performance.now() + MONITOR_MS;
  let drovePerfMs = -Infinity;
  setInterval(() => {
    const t = performance.now();
    const late = Math.max(0, t - expected);
    expected = t + MONITOR_MS;
    gov.lagMs = 0.7 * gov.lagMs + 0.3 * late;
    gov.worstLagMs = Math.max(gov.worstLagMs, late);
    if (driving()) drovePerfMs = t;
    gov.step = nextStep(gov, t - drovePerfMs < DRIVE_HOLD_MS);
    patchAnimationFrames();
    const slowed = gov.step > 0 && $("view-toggle").checked;
    $("view-warning").textContent = slowed
      ? `3-D view slowed to keep teleop responsive (no GPU?): ≤ ${Math.round(1000 / FRAME_STEPS_MS[gov.step])} frames/s`
      : "";
  }, MONITOR_MS);

  return { state: gov, apply };
}
