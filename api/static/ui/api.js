// Calls to the service that served this page, with the bearer token the user typed
// (kept in sessionStorage: typed once per browser tab session, never sent elsewhere).

const TOKEN_KEY = "framegraph.token";
const READ_TIMEOUT_MS = 15000;
const BASE = new URL("./", document.baseURI); // the service's root (the page is BASE/ui)

export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

export function getToken() {
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

export function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
}

export function headers(extra = {}) {
  const h = { Accept: "application/json", ...extra };
  const t = getToken();
  if (t) h.Authorization = `Bearer ${t}`;
  return h;
}

export function url(path, params) {
  const u = new URL(path.replace(/^\//, ""), BASE);
  if (params) for (const [k, v] of Object.entries(params)) if (v != null) u.searchParams.set(k, v);
  return u;
}

export async function getJSON(path, params, { signal } = {}) {
  return (await getJSONIfChanged(path, params, null, { signal })).body;
}

// A conditional read: with the ETag of an earlier answer, { notModified: true } when the
// service answers 304 (nothing changed: no body sent); else { body, etag }.
export async function getJSONIfChanged(path, params, etag, { signal } = {}) {
  const h = headers();
  if (etag) h["If-None-Match"] = etag;
  // a read the service never answers must not stop the page's polling for good
  const sig = signal || AbortSignal.timeout(READ_TIMEOUT_MS);
  const resp = await fetch(url(path, params), { headers: h, signal: sig, cache: "no-store" });
  if (resp.status === 304) return { notModified: true, body: null, etag };
  let body = null;
  try {
    body = await resp.json();
  } catch {
    body = null;
  }
  if (!resp.ok) {
    const err = (body && body.error) || {};
    throw new ApiError(resp.status, err.code || "http_error", err.message || `${resp.status} ${resp.statusText}`);
  }
  return { notModified: false, body, etag: resp.headers.get("ETag") };
}
