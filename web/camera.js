// Camera panel: the live raw frame with the fitted circles, the centre and the forward
// direction drawn over it; nudge (buttons) or drag them; the unwarped panorama beside it;
// "Fit", "Check by turning", "Save". Self-contained: talks only to /api/camera*.
// Owns `cam` (the draft camera, the newest frame, the drag), also `window.retraceCamera`.
// Drag on the frame: near the centre moves it, near a circle resizes it, anywhere else
// marks the forward direction (the angle from the centre to the pointer).
import { request } from "./api.js";
import { $ } from "./util.js";

const FIELDS = ["cx", "cy", "r0", "r1", "fwd"];
const cam = {
  draft: null,        // the camera being edited (API CameraBody)
  frame: null,        // the newest raw frame (ImageBitmap or Image)
  frameShape: null,   // [h, w]
  frameLoads: 0,
  panoramaLoads: 0,
  drag: null,
  timer: null,
  panoTimer: null,
  busy: false,
};
window.retraceCamera = cam;

function say(text, isError) {
  const el = $("camera-message");
  el.textContent = text;
  el.classList.toggle("error", !!isError);
}

// ---------------------------------------------------------------- draft <-> inputs
function toInputs() {
  const d = cam.draft;
  $("camera-cx").value = d.center_px[0].toFixed(1);
  $("camera-cy").value = d.center_px[1].toFixed(1);
  $("camera-r0").value = d.radius_px[0].toFixed(1);
  $("camera-r1").value = d.radius_px[1].toFixed(1);
  $("camera-fwd").value = d.forward_deg.toFixed(1);
  $("camera-cw").checked = !!d.bearing_clockwise;
}

function fromInputs() {
  const v = Object.fromEntries(FIELDS.map((f) => [f, parseFloat($("camera-" + f).value)]));
  if (Object.values(v).some((x) => !isFinite(x))) return false;
  cam.draft = Object.assign({}, cam.draft, {
    center_px: [v.cx, v.cy],
    radius_px: [v.r0, v.r1],
    forward_deg: ((v.fwd % 360) + 360) % 360,
    bearing_clockwise: $("camera-cw").checked,
  });
  return true;
}

function changed() {
  toInputs();
  draw();
  schedulePanorama();
}

// ---------------------------------------------------------------- drawing
function scale() {
  const canvas = $("camera-raw");
  return cam.frameShape ? canvas.width / cam.frameShape[1] : 1;
}

function draw() {
  const canvas = $("camera-raw");
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (cam.frame) ctx.drawImage(cam.frame, 0, 0, canvas.width, canvas.height);
  if (!cam.draft) return;
  const s = scale();
  const [cx, cy] = cam.draft.center_px.map((x) => x * s);
  const [r0, r1] = cam.draft.radius_px.map((r) => r * s);
  ctx.lineWidth = 2;
  ctx.strokeStyle = "#00e5ff";  // inner edge
  ctx.beginPath(); ctx.arc(cx, cy, Math.abs(r0), 0, 2 * Math.PI); ctx.stroke();
  ctx.strokeStyle = "#ffd600";  // outer edge
  ctx.beginPath(); ctx.arc(cx, cy, Math.abs(r1), 0, 2 * Math.PI); ctx.stroke();
  const a = cam.draft.forward_deg * Math.PI / 180;  // CCW from +x as displayed
  ctx.strokeStyle = "#ff1744";  // forward
  ctx.beginPath(); ctx.moveTo(cx, cy);
  ctx.lineTo(cx + r1 * Math.cos(a), cy - r1 * Math.sin(a)); ctx.stroke();
  const right = a + (cam.draft.bearing_clockwise ? -1 : 1) * Math.PI / 2;  // bearing +90
  ctx.fillStyle = "#ff1744";
  ctx.font = "12px sans-serif";
  ctx.fillText("ahead", cx + (r1 + 6) * Math.cos(a) - 14, cy - (r1 + 6) * Math.sin(a));
  ctx.fillText("right", cx + (r1 - 24) * Math.cos(right) - 12, cy - (r1 - 24) * Math.sin(right));
  ctx.fillStyle = "#76ff03";  // centre
  ctx.fillRect(cx - 3, cy - 3, 7, 7);
}

// ---------------------------------------------------------------- frames and panorama
async function loadFrame() {
  try {
    const blob = await (await request("GET", "api/camera/frame.jpg")).blob();
    const image = await createImageBitmap(blob);
    cam.frame = image;
    cam.frameShape = [image.height, image.width];
    const canvas = $("camera-raw");
    const w = canvas.clientWidth || 480;
    canvas.width = w;
    canvas.height = Math.round(w * image.height / image.width);
    cam.frameLoads += 1;
    draw();
  } catch (error) {
    say("no camera frame: " + error.message, true);
  }
}

function schedulePanorama() {
  clearTimeout(cam.panoTimer);
  cam.panoTimer = setTimeout(loadPanorama, 120);
}

async function loadPanorama() {
  if (!cam.draft) return;
  try {
    const blob = await (await request("POST", "api/camera/panorama", cam.draft)).blob();
    const img = $("camera-pano");
    const old = img.src;
    img.src = URL.createObjectURL(blob);
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    cam.panoramaLoads += 1;
  } catch (error) {
    say("preview: " + error.message, true);
  }
}

// ---------------------------------------------------------------- actions
async function run(label, action) {
  if (cam.busy) return;
  cam.busy = true;
  document.querySelectorAll("#camera-actions button").forEach((b) => { b.disabled = true; });
  say(label + "…", false);
  try {
    await action();
  } catch (error) {
    say(label + " failed: " + error.message, true);
  } finally {
    cam.busy = false;
    document.querySelectorAll("#camera-actions button").forEach((b) => { b.disabled = false; });
  }
}

async function fit() {
  const frames = parseInt($("camera-fit-frames").value, 10) || 1;
  const res = await (await request("POST", "api/camera/fit", { frames, interval_s: 0.25 })).json();
  cam.draft = Object.assign({}, cam.draft, {
    center_px: res.camera.center_px, radius_px: res.camera.radius_px,
  });
  changed();
  const notes = res.warnings.length ? " · " + res.warnings.join(" · ") : "";
  say(`fit: centre (${res.center_px[0].toFixed(1)}, ${res.center_px[1].toFixed(1)}) px, ` +
      `radii ${res.radius_px[0].toFixed(1)}–${res.radius_px[1].toFixed(1)} px, residual ` +
      `${res.residual_px.toFixed(2)} px, ${res.frames_used} frame(s) (${res.cue})${notes}`, false);
}

async function check() {
  const turn = parseFloat($("camera-turn").value) || 30;
  const res = await (await request("POST", "api/camera/check",
    { camera: cam.draft, turn_deg: turn })).json();
  cam.lastCheck = res;
  $("camera-check-result").textContent = res.summary;
  const good = res.bearing_ok && res.scale_ok && res.centre_ok !== false;
  $("camera-check-result").classList.toggle("error", !good);
  $("camera-apply").hidden = res.bearing_ok;
  say(`check: commanded ${res.commanded_deg.toFixed(1)}°, measured ${res.measured_deg.toFixed(1)}°`,
      false);
}

function applyCorrection() {
  if (!cam.lastCheck) return;
  cam.draft = Object.assign({}, cam.draft,
    { bearing_clockwise: cam.lastCheck.corrected.bearing_clockwise });
  $("camera-apply").hidden = true;
  changed();
  say("correction applied (not saved yet)", false);
}

async function save() {
  const res = await (await request("PUT", "api/camera", cam.draft)).json();
  say("saved to " + res.camera_file + "; the console uses it now", false);
}

// ---------------------------------------------------------------- nudges and drags
function nudge(what, step) {
  const d = cam.draft;
  if (!d) return;
  if (what === "x") d.center_px = [d.center_px[0] + step, d.center_px[1]];
  if (what === "y") d.center_px = [d.center_px[0], d.center_px[1] + step];
  if (what === "r0") d.radius_px = [Math.max(0, d.radius_px[0] + step), d.radius_px[1]];
  if (what === "r1") d.radius_px = [d.radius_px[0], d.radius_px[1] + step];
  if (what === "fwd") d.forward_deg = (((d.forward_deg + step) % 360) + 360) % 360;
  changed();
}

function pointer(event) {
  const canvas = $("camera-raw");
  const rect = canvas.getBoundingClientRect();
  const s = scale() * rect.width / canvas.width;
  return [(event.clientX - rect.left) / s, (event.clientY - rect.top) / s, s];
}

function onDown(event) {
  if (!cam.draft) return;
  const [x, y, s] = pointer(event);
  const [cx, cy] = cam.draft.center_px;
  const dist = Math.hypot(x - cx, y - cy);
  const grab = 8 / s;  // 8 screen px
  if (dist < grab) cam.drag = "centre";
  else if (Math.abs(dist - cam.draft.radius_px[0]) < grab) cam.drag = "r0";
  else if (Math.abs(dist - cam.draft.radius_px[1]) < grab) cam.drag = "r1";
  else cam.drag = "forward";
  $("camera-raw").setPointerCapture(event.pointerId);
  onMove(event);
}

function onMove(event) {
  if (!cam.drag) return;
  const [x, y] = pointer(event);
  const d = cam.draft;
  const [cx, cy] = d.center_px;
  if (cam.drag === "centre") d.center_px = [x, y];
  if (cam.drag === "r0") d.radius_px = [Math.hypot(x - cx, y - cy), d.radius_px[1]];
  if (cam.drag === "r1") d.radius_px = [d.radius_px[0], Math.hypot(x - cx, y - cy)];
  if (cam.drag === "forward") {
    d.forward_deg = ((Math.atan2(cy - y, x - cx) * 180 / Math.PI) + 360) % 360;
  }
  changed();
}

function onUp() { cam.drag = null; }

// ---------------------------------------------------------------- life cycle
async function open() {
  try {
    const info = await (await request("GET", "api/camera")).json();
    cam.draft = info.camera;
    $("camera-file").textContent = info.camera_file || "none (set camera.camera_file)";
    toInputs();
    await loadFrame();
    schedulePanorama();
  } catch (error) {
    say("camera: " + error.message, true);
  }
  clearInterval(cam.timer);
  cam.timer = setInterval(() => { if (!cam.drag) { loadFrame(); schedulePanorama(); } }, 1500);
}

function close() { clearInterval(cam.timer); cam.timer = null; }

function init() {
  const panel = $("camera-details");
  if (!panel) return;
  panel.addEventListener("toggle", () => (panel.open ? open() : close()));
  FIELDS.concat(["cw"]).forEach((f) => $("camera-" + f).addEventListener("change", () => {
    if (fromInputs()) { draw(); schedulePanorama(); } else { say("enter numbers", true); }
  }));
  document.querySelectorAll("#camera-nudges button").forEach((b) => {
    b.addEventListener("click", () => nudge(b.dataset.what, parseFloat(b.dataset.step)));
  });
  const canvas = $("camera-raw");
  canvas.addEventListener("pointerdown", onDown);
  canvas.addEventListener("pointermove", onMove);
  canvas.addEventListener("pointerup", onUp);
  canvas.addEventListener("pointercancel", onUp);
  $("camera-fit").addEventListener("click", () => run("fit", fit));
  $("camera-check").addEventListener("click", () => run("check by turning", check));
  $("camera-save").addEventListener("click", () => run("save", save));
  $("camera-apply").addEventListener("click", applyCorrection);
  if (panel.open) open();
}

if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
else init();
