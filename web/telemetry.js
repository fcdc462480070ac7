// The `WS /ws/telemetry` subscription: one socket, re-opened 1 s after it closes; each
// message's topics (`status`, `teach`, `run`, `nav`) go to the handler of that name.
// Owns the socket; what the topics update belongs to the handlers' panels.
import { wsUrl } from "./api.js";

const RECONNECT_MS = 1000;

/** handlers: {status(s), teach(t), run(r), nav(n)}, each optional. */
export function connectTelemetry(handlers) {
  const ws = new WebSocket(wsUrl("/ws/telemetry"));
  ws.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    for (const topic of ["status", "teach", "run", "nav"]) {
      if (msg[topic] && handlers[topic]) handlers[topic](msg[topic]);
    }
  };
  ws.onclose = () => setTimeout(() => connectTelemetry(handlers), RECONNECT_MS);
}
