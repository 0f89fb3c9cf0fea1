// The one HTTP helper of every page (dashboard, labeler, score page): JSON in and out, the access
// token on requests that change something, the server's `detail` as the reason of an error.
//
// One request, two ways to take its outcome:
// - `request(method, path, body, { signal, headers })` resolves `{ ok, status, data }` and never
//   throws for an HTTP error or an unreachable server (`status` 0, `data.detail` says so): for
//   pages that show the reason and carry on (labeler, score page).
// - `api.get(path)` / `api.post(path, body)` resolve the parsed body and throw an `ApiError`
//   (status, message = the reason) otherwise (dashboard).
// An aborted request (`signal`) rejects with its AbortError either way.

export const TOKEN_KEY = "groundgazer.apiToken";
const UNREACHABLE = "The server cannot be reached.";

export class ApiError extends Error {
  /** @param {number} status HTTP status (0: the server could not be reached) @param {string} message @param {any} data the error body */
  constructor(status, message, data = null) {
    super(message);
    this.status = status;
    this.data = data;
  }
}

export function getToken() {
  try { return localStorage.getItem(TOKEN_KEY) || ""; } catch { return ""; }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch { /* private mode: keep it for this page only */ }
}

/** The human-readable reason in a FastAPI error body: a string, or a list of validation errors. */
export function detailText(body, fallback) {
  const detail = body && body.detail;
  if (typeof detail === "string" && detail) return detail;
  if (Array.isArray(detail) && detail.length) {
    return detail
      .map((d) => {
        const where = Array.isArray(d.loc) ? d.loc.filter((p) => p !== "body").join(".") : "";
        return where ? `${where}: ${d.msg}` : d.msg || JSON.stringify(d);
      })
      .join("\n");
  }
  if (detail && typeof detail === "object") return JSON.stringify(detail);
  return fallback;
}

/** One JSON request; resolves `{ ok, status, statusText, data }` (data: the parsed body or null). */
export async function request(method, path, body, { signal, headers = {} } = {}) {
  const sent = { Accept: "application/json", ...headers };
  if (body !== undefined) sent["Content-Type"] = "application/json";
  const token = getToken();
  if (token && method !== "GET") sent.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(path, { method, headers: sent, body: body === undefined ? undefined : JSON.stringify(body), signal, cache: "no-store" });
  } catch (err) {
    if (err && err.name === "AbortError") throw err;
    return { ok: false, status: 0, statusText: "", data: { detail: UNREACHABLE } };
  }
  const text = await response.text();
  let data = null;
  if (text) {
    try { data = JSON.parse(text); } catch { data = null; }
  }
  return { ok: response.ok, status: response.status, statusText: response.statusText, data };
}

async function requestOrThrow(method, path, body, options) {
  const res = await request(method, path, body, options);
  if (!res.ok) {
    throw new ApiError(res.status, detailText(res.data, `${res.status} ${res.statusText || "error"}`), res.data);
  }
  return res.data;
}

export const api = {
  get: (path, opts) => requestOrThrow("GET", path, undefined, opts),
  post: (path, body, opts) => requestOrThrow("POST", path, body ?? {}, opts),
};

/** Fetch all pages of `/api/runs/{id}/poses` (by offset), calling `onPage(rows)` for each. */
export async function fetchPoses(runId, { start = null, pageSize = 10000, signal, onPage } = {}) {
  let offset = 0;
  let total = 0;
  for (;;) {
    const params = new URLSearchParams({ limit: String(pageSize), offset: String(offset) });
    if (start !== null) params.set("start", String(start));
    const page = await api.get(`/api/runs/${runId}/poses?${params}`, { signal });
    const rows = (page && page.data) || [];
    total = page && typeof page.count === "number" ? page.count : offset + rows.length;
    onPage(rows, { offset, total });
    offset += rows.length;
    if (rows.length < pageSize || offset >= total) return offset;
  }
}
