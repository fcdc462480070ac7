// The Run panel's message line (`#run-message`) and hint (`#run-hint`): where E-STOP, runs
// and the simulator controls report to the operator. Owns no state (the DOM is the state).
import { $, show } from "./util.js";

export function say(text, isError) { show("run-message", text, isError); }

/** The server's hint for a refusal (what to do about it); "" clears it. */
export function hint(text) { $("run-hint").textContent = text || ""; }
