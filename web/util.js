// Small DOM and REST helpers shared by the page's modules.

export const $ = (id) => document.getElementById(id);

/** An error from the REST API, with the server's `detail` and optional `hint`. */
export class ApiError extends Error {
  constructor(status, detail, hint) {
    super(detail);
    this.status = status;
    this.hint = hint || null;
  }
}

export async function api(method, path, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const response = await fetch(path, init);
  if (response.status === 204) return null;
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { detail: text }; }
  if (!response.ok) {
    let detail = data && data.detail;
    if (Array.isArray(detail)) detail = detail.map((d) => d.msg).join("; ");
    if (detail && typeof detail === "object") detail = detail.detail || JSON.stringify(detail);
    const hint = (data && data.hint) || (data && data.detail && data.detail.hint);
    throw new ApiError(response.status, detail || response.statusText, hint);
  }
  return data;
}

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
