// The REST and WebSocket edge of the page: `api` (JSON in, JSON out), `request` (the raw
// response, for images), `ApiError` with the server's detail and hint, and `wsUrl`.
// Owns no state.

/** An error from the REST API, with the server's `detail` and optional `hint`. */
export class ApiError extends Error {
  constructor(status, detail, hint) {
    super(detail);
    this.status = status;
    this.hint = hint || null;
  }
}

/** `ws(s)://host/path` on the page's own origin. */
export function wsUrl(path) {
  return (location.protocol === "https:" ? "wss://" : "ws://") + location.host + path;
}

/** The response of a request, or an `ApiError` unless it is 2xx. */
export async function request(method, path, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const response = await fetch(path, init);
  if (!response.ok) throw errorOf(response, await response.text());
  return response;
}

/** The JSON answer of a request (null for 204 or an empty body), or an `ApiError`. */
export async function api(method, path, body) {
  const response = await request(method, path, body);
  if (response.status === 204) return null;
  const text = await response.text();
  try { return text ? JSON.parse(text) : null; } catch (e) { return { detail: text }; }
}

/** The error text of a failed response: FastAPI's `detail` (a string, a list of validation
 * errors or an object with its own `detail`), else the body, else the status. */
function errorOf(response, text) {
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { detail: text }; }
  let detail = data && data.detail;
  if (Array.isArray(detail)) detail = detail.map((d) => d.msg).join("; ");
  if (detail && typeof detail === "object") detail = detail.detail || JSON.stringify(detail);
  const hint = (data && data.hint) || (data && data.detail && data.detail.hint);
  return new ApiError(response.status, detail || response.statusText || `HTTP ${response.status}`, hint);
}
