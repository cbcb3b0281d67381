// Talking to the server: the API under /api, the access token.

import { $, state } from "./state.js";

export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

// URLs the browser fetches by itself (img, EventSource, download links) carry the token in
// the query; fetch() sends it as a header.
export function apiUrl(path) {
  const url = new URL(path, window.location.origin);
  if (state.token) url.searchParams.set("token", state.token);
  return url.pathname + url.search;
}

export async function api(path, options = {}) {
  const headers = new Headers(options.headers || {});
  if (state.token) headers.set("Authorization", `Bearer ${state.token}`);
  let response;
  try {
    response = await fetch(path, { ...options, headers });
  } catch (err) {
    throw new ApiError(0, "The server did not answer. Is chitrakar serve still running?");
  }
  if (response.status === 401) showTokenNeeded();
  if (!response.ok) {
    let detail = `${response.status} ${response.statusText}`;
    try {
      const body = await response.json();
      if (body && body.detail) detail = typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail);
    } catch (err) {
      // not JSON: keep the status line
    }
    throw new ApiError(response.status, detail);
  }
  return response;
}

export async function apiJson(path, options) {
  return (await api(path, options)).json();
}

export function postJson(path, body) {
  return apiJson(path, {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
}

export function readToken() {
  const fromHash = new URLSearchParams(window.location.hash.slice(1)).get("token");
  const query = new URLSearchParams(window.location.search);
  const token = fromHash || query.get("token");
  if (token) {
    sessionStorage.setItem("chitrakar-token", token);
    // keep it out of the address bar, the history and screenshots
    query.delete("token");
    const search = query.toString();
    history.replaceState(null, "", window.location.pathname + (search ? `?${search}` : ""));
  }
  return token || sessionStorage.getItem("chitrakar-token");
}

function showTokenNeeded() {
  $("token-wrong").hidden = !state.token; // one was given, and refused
  $("token-needed").hidden = false;
  $("main").hidden = true;
}
