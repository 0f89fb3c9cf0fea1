// HTTP helpers for the GroundGazer API: JSON in and out, errors carry the server's `detail`.

const TOKEN_KEY = "groundgazer.apiToken";

export class ApiError extends Error {
  /** @param {number} status HTTP status (0: the server could not be reached) @param {string} message */
  constructor(status, message) {
    super(message);
    this.status = status;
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

async function request(method, path, body, { signal } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const token = getToken();
  if (token && method !== "GET") headers.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body), signal, cache: "no-store" });
  } catch (err) {
    if (err && err.name === "AbortError") throw err;
    throw new ApiError(0, "The server cannot be reached.");
  }
  const text = await response.text();
  let parsed = null;
  if (text) {
    try { parsed = JSON.parse(text); } catch { parsed = null; }
  }
  if (!response.ok) {
    throw new ApiError(response.status, detailText(parsed, `${response.status} ${response.statusText || "error"}`));
  }
  return parsed;
}

export const api = {
  get: (path, opts) => request("GET", path, undefined, opts),
  post: (path, body, opts) => request("POST", path, body ?? {}, opts),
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
