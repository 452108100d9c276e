// Calls to the service that served this page, with the bearer token the user typed
// (kept in sessionStorage: typed once per browser tab session, never sent elsewhere).

const TOKEN_KEY = "framegraph.token";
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
  const resp = await fetch(url(path, params), { headers: headers(), signal, cache: "no-store" });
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
  return body;
}
