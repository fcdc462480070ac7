// Small DOM and formatting helpers shared by the page's modules (REST lives in api.js).
// Owns no state.

export const $ = (id) => document.getElementById(id);

export function show(id, text, isError) {
  const node = $(id);
  node.textContent = text;
  node.classList.toggle("error", !!isError);
}

export function fmt(x, digits, unit) {
  return (x === null || x === undefined || !isFinite(x)) ? "–" : x.toFixed(digits) + (unit || "");
}

/** Degrees wrapped to (-180, 180]. */
export function wrapDeg(deg) {
  if (deg === null || deg === undefined || !isFinite(deg)) return deg;
  let d = ((deg + 180) % 360 + 360) % 360 - 180;
  if (d === -180) d = 180;
  return d;
}

export function el(tag, attrs, text) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

/** "MM-DD hh:mm", local time. */
export function shortDate(unixS) {
  const d = new Date(unixS * 1000);
  const two = (n) => String(n).padStart(2, "0");
  return `${two(d.getMonth() + 1)}-${two(d.getDate())} ${two(d.getHours())}:${two(d.getMinutes())}`;
}
