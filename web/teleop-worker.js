// Teleop sender, in a dedicated Web Worker so that a busy main thread (the 3-D view rendering
// without a GPU) cannot starve the 20 Hz command stream.
//
// The worker owns the `WS /ws/teleop` socket and its own 20 Hz timer. The main thread only
// posts input changes and a heartbeat:
//   {type: "connect", url}            open (and keep re-opening) the socket
//   {type: "input", v, w, deadman}    the operator's current command; deadman false = released
//   {type: "alive"}                   heartbeat (~10 Hz); without one for ALIVE_TIMEOUT_MS the
//                                     worker treats the page as frozen and stops
//   {type: "takeover"}                ask the server for the teleop role
// The worker posts back {type: "server", msg} for every server message, {type: "socket",
// open, code} on open/close and {type: "stats", sent, maxGapMs, ...} twice a second.
"use strict";

const TELEOP_HZ = 20;
const ALIVE_TIMEOUT_MS = 500;
const STATS_MS = 250;

const st = {
  url: null,
  ws: null,
  open: false,
  input: { v: 0, w: 0, deadman: false },
  lastAliveMs: 0,
  moving: false,        // the last command sent asked for motion
  seq: 0,
  sent: 0,
  sentMoving: 0,
  maxGapMs: 0,
  lastSentMs: null,
  frozenStops: 0,
};

function now() { return performance.now(); }

function send(obj) {
  if (!st.ws || st.ws.readyState !== WebSocket.OPEN) return false;
  st.ws.send(JSON.stringify(obj));
  return true;
}

function sendCommand(v, w, deadman) {
  st.seq += 1;
  const t = now();
  if (deadman && st.moving && st.lastSentMs !== null) {
    st.maxGapMs = Math.max(st.maxGapMs, t - st.lastSentMs);
  }
  if (!send({ v, w, deadman, seq: st.seq, t_client_ms: Date.now() })) return;
  st.lastSentMs = t;
  st.sent += 1;
  if (deadman) st.sentMoving += 1;
  st.moving = deadman;
}

/** One stop, at once, if this page was driving. */
function stopIfMoving() {
  if (st.moving) sendCommand(0, 0, false);
}

function pageAlive() { return now() - st.lastAliveMs <= ALIVE_TIMEOUT_MS; }

function tick() {
  if (st.input.deadman && pageAlive()) {
    sendCommand(st.input.v, st.input.w, true);
  } else if (st.moving) {
    if (st.input.deadman) st.frozenStops += 1;   // the page stopped answering
    sendCommand(0, 0, false);
  }
}

function connect() {
  const ws = new WebSocket(st.url);
  st.ws = ws;
  ws.onopen = () => { st.open = true; postMessage({ type: "socket", open: true }); };
  ws.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    postMessage({ type: "server", msg });
  };
  ws.onclose = (event) => {
    st.open = false;
    st.moving = false;
    postMessage({ type: "socket", open: false, code: event.code, reason: event.reason });
    setTimeout(connect, 1000);
  };
}

onmessage = (event) => {
  const m = event.data;
  st.lastAliveMs = now();
  if (m.type === "connect") {
    st.url = m.url;
    connect();
  } else if (m.type === "input") {
    const wasHeld = st.input.deadman;
    st.input = { v: m.v, w: m.w, deadman: !!m.deadman };
    if (!st.input.deadman) stopIfMoving();
    else if (!wasHeld) tick();            // start at once, not at the next tick
  } else if (m.type === "takeover") {
    send({ takeover: true });
  }
};

setInterval(tick, 1000 / TELEOP_HZ);
setInterval(() => postMessage({
  type: "stats", sent: st.sent, sentMoving: st.sentMoving, maxGapMs: st.maxGapMs,
  frozenStops: st.frozenStops, open: st.open,
}), STATS_MS);
