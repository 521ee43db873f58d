// HTTP client of the crdesign API: the bearer token (sessionStorage), JSON requests and the
// job event stream read with fetch() (EventSource cannot send an Authorization header).

const KEY = "crdesign.apiKey";
// the names the service's layers share (GET /v1/meta), loaded at sign-in: job states,
// objectives with their units, algorithms, modes
export const meta = { objectives: [], algorithms: [], modes: [] };
export const FINAL = new Set();

/** Load the shared names with the given token; resolves with them. */
export async function loadMeta(token) {
  const m = await api("/v1/meta", { token });
  Object.assign(meta, m);
  FINAL.clear();
  for (const s of m.final_states) FINAL.add(s);
  return meta;
}

export const auth = {
  get token() {
    return sessionStorage.getItem(KEY) || "";
  },
  set(token) {
    sessionStorage.setItem(KEY, token);
  },
  clear() {
    sessionStorage.removeItem(KEY);
  },
};

export class ApiError extends Error {
  constructor(status, body, message) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.body = body;
  }
}

let unauthorized = () => {};
/** Called with the ApiError when a request made with the stored token gets a 401. */
export function onUnauthorized(fn) {
  unauthorized = fn;
}

/** A readable message from an error body: {"detail": "..."} or FastAPI's list of errors. */
export function detailMessage(body, fallback = "request failed") {
  if (body && typeof body === "object") {
    const d = body.detail;
    if (typeof d === "string") return d;
    if (Array.isArray(d)) {
      return d
        .map((e) => {
          const loc = Array.isArray(e.loc) ? e.loc.filter((p) => p !== "body").join(".") : "";
          return loc ? `${loc}: ${cleanMsg(e.msg)}` : cleanMsg(e.msg);
        })
        .join("\n");
    }
  }
  if (typeof body === "string" && body.trim()) return body.trim().slice(0, 300);
  return fallback;
}

export function cleanMsg(msg) {
  return String(msg ?? "").replace(/^Value error, /, "");
}

/**
 * One request. Options: method, json (a body to send as JSON), form (FormData), token
 * (default the stored one), signal, headers. Resolves with the parsed JSON body; rejects
 * with an ApiError (status 0 for network failures) or an AbortError.
 */
export async function api(path, { method = "GET", json, form, token, signal, headers = {} } = {}) {
  const useStored = token === undefined;
  const tok = useStored ? auth.token : token;
  const h = { Accept: "application/json", ...headers };
  if (tok) h.Authorization = `Bearer ${tok}`;
  let body;
  if (json !== undefined) {
    h["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  } else if (form !== undefined) {
    body = form;
  }
  let res;
  try {
    res = await fetch(path, { method, headers: h, body, signal, cache: "no-store" });
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new ApiError(0, null, `cannot reach the server (${err.message})`);
  }
  const text = await res.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = text;
    }
  }
  if (!res.ok) {
    const err = new ApiError(
      res.status,
      data,
      detailMessage(data, `${res.status} ${res.statusText || "error"}`),
    );
    // seconds to wait before asking again (a result still being certified), or null
    err.retryAfter = Number(res.headers.get("Retry-After")) || null;
    if (res.status === 401 && useStored) unauthorized(err);
    throw err;
  }
  return data;
}

function parseEvent(block) {
  let id = null;
  let event = "message";
  const data = [];
  let any = false;
  for (const line of block.split("\n")) {
    if (!line || line.startsWith(":")) continue; // a comment (": ping" heartbeat)
    const colon = line.indexOf(":");
    const field = colon < 0 ? line : line.slice(0, colon);
    let value = colon < 0 ? "" : line.slice(colon + 1);
    if (value.startsWith(" ")) value = value.slice(1);
    any = true;
    if (field === "id") id = value;
    else if (field === "event") event = value;
    else if (field === "data") data.push(value);
  }
  if (!any) return null;
  let parsed = data.join("\n");
  try {
    parsed = JSON.parse(parsed);
  } catch {
    /* keep the text */
  }
  return { id, event, data: parsed };
}

/**
 * Read /v1/jobs/{id}/events until the server closes it. cursor.lastEventId is sent as
 * Last-Event-ID and advanced as events arrive (so a retry resumes where this stopped).
 * onEvent({id, event, data}) is called per event; onOpen() once the stream is up.
 * Resolves with {final} (whether a final state event was seen); rejects on a failed
 * request, a broken stream or idleMs without a byte (the server sends heartbeats).
 */
export async function streamEvents(jobId, { cursor, signal, onEvent, onOpen, idleMs = 45000 }) {
  const ctrl = new AbortController();
  const stop = () => ctrl.abort();
  if (signal) {
    if (signal.aborted) ctrl.abort();
    signal.addEventListener("abort", stop);
  }
  let idle = null;
  let idleFired = false;
  const arm = () => {
    clearTimeout(idle);
    idle = setTimeout(() => {
      idleFired = true;
      ctrl.abort();
    }, idleMs);
  };
  const headers = { Accept: "text/event-stream", Authorization: `Bearer ${auth.token}` };
  if (cursor.lastEventId) headers["Last-Event-ID"] = cursor.lastEventId;
  try {
    arm();
    let res;
    try {
      res = await fetch(`/v1/jobs/${encodeURIComponent(jobId)}/events`, {
        headers,
        signal: ctrl.signal,
        cache: "no-store",
      });
    } catch (err) {
      if (signal?.aborted) throw err;
      throw new ApiError(0, null, idleFired ? "event stream timed out" : `stream failed (${err.message})`);
    }
    if (!res.ok) {
      let data = null;
      try {
        data = await res.json();
      } catch {
        /* no body */
      }
      const err = new ApiError(res.status, data, detailMessage(data, `${res.status}`));
      if (res.status === 401) unauthorized(err);
      throw err;
    }
    if (!res.body || typeof res.body.getReader !== "function") {
      throw new ApiError(0, null, "this browser cannot read streamed responses");
    }
    onOpen?.();
    const reader = res.body.getReader();
    const decoder = new TextDecoder();
    let buf = "";
    let final = false;
    for (;;) {
      let chunk;
      try {
        chunk = await reader.read();
      } catch (err) {
        if (signal?.aborted) throw err;
        throw new ApiError(0, null, idleFired ? "event stream timed out" : `stream broke (${err.message})`);
      }
      if (chunk.done) break;
      arm();
      buf += decoder.decode(chunk.value, { stream: true }).replace(/\r\n?/g, "\n");
      let cut;
      while ((cut = buf.indexOf("\n\n")) >= 0) {
        const block = buf.slice(0, cut);
        buf = buf.slice(cut + 2);
        const ev = parseEvent(block);
        if (!ev) continue;
        if (ev.id) cursor.lastEventId = ev.id;
        if (ev.event === "state" && FINAL.has(ev.data?.state)) final = true;
        onEvent(ev);
      }
    }
    return { final };
  } finally {
    clearTimeout(idle);
    signal?.removeEventListener("abort", stop);
  }
}
