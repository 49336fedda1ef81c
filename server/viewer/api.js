// The server's HTTP API as the viewer uses it: JSON fetches with the bearer token, and the
// event stream of one environment (EventSource cannot send headers: the token goes as the
// `token` query parameter, which the server accepts on event streams only).

const TOKEN_KEY = "artisynth-viewer-token";

// The server root, derived from where this module was served (`/viewer/api.js`), so the page
// also works behind a reverse proxy that adds a path prefix.
const ROOT = new URL("../", import.meta.url);

/** An HTTP error with the problem+json details the server sent. */
export class ApiError extends Error {
  constructor(status, problem) {
    super((problem && (problem.detail || problem.title)) || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

export function getToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

export function setToken(token) {
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    // Storage disabled: the token lives as long as the page.
  }
  memoryToken = token;
}

let memoryToken = getToken();

function url(path, params) {
  const u = new URL(path.replace(/^\//, ""), ROOT);
  for (const [k, v] of Object.entries(params || {})) u.searchParams.set(k, String(v));
  return u;
}

/** GET (or another method) a JSON route; throws ApiError on an error status. */
export async function fetchJson(path, { method = "GET", body } = {}) {
  const headers = { Accept: "application/json" };
  if (memoryToken) headers.Authorization = `Bearer ${memoryToken}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const resp = await fetch(url(path), {
    method,
    headers,
    body: body === undefined ? undefined : JSON.stringify(body),
    cache: "no-store",
  });
  const text = await resp.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = null;
  }
  if (!resp.ok) throw new ApiError(resp.status, data);
  return data;
}

export const listEnvs = () => fetchJson("/envs").then((r) => r.envs || []);
export const describeEnv = (id) => fetchJson(`/envs/${id}`);
export const getModel = (name) => fetchJson(`/models/${encodeURIComponent(name)}`);
export const getState = (id) => fetchJson(`/envs/${id}/state`);

/**
 * A stream frame (the shape of `frame` events and replay files) made of `GET /envs/{id}` (the
 * counters) and `GET /envs/{id}/state` (the snapshot): what is on the server now, drawn before
 * the stream's first frame arrives. The last step's reward and info are not in a snapshot.
 */
export function frameOfState(id, summary, snap) {
  return {
    env: id,
    model: snap.model,
    episode: summary.episodes,
    total_steps: summary.total_steps,
    step: snap.step,
    time: snap.time,
    diverged: snap.diverged,
    bodies: (snap.bodies || []).map((b) => ({
      name: b.name,
      kind: b.kind,
      position: b.position,
      orientation: b.orientation,
    })),
    target: snap.target,
    muscles: (snap.muscles || []).map((m) => ({
      name: m.name,
      group: m.group,
      side: m.side,
      excitation: m.excitation,
      activation: m.activation,
      force: m.force,
      path: m.path,
    })),
    reward: null,
    terminated: false,
    truncated: false,
    info: null,
  };
}

/**
 * Watch environment `id`: calls onFrame(frame) for every `frame` event, onEnd(reason, detail)
 * once when the server ends the stream, onStatus(state) on "open" / "error" / "closed".
 * Returns a function that closes the stream.
 */
export function watchEnv(id, { onFrame, onEnd, onStatus, fps }) {
  const params = {};
  if (fps) params.fps = fps;
  if (memoryToken) params.token = memoryToken;
  const es = new EventSource(url(`/envs/${id}/events`, params));
  let closed = false;
  const close = () => {
    if (!closed) {
      closed = true;
      es.close();
      onStatus && onStatus("closed");
    }
  };
  es.addEventListener("open", () => onStatus && onStatus("open"));
  es.addEventListener("frame", (e) => {
    let frame;
    try {
      frame = JSON.parse(e.data);
    } catch (err) {
      console.error("bad frame", err);
      return;
    }
    onFrame(frame);
  });
  es.addEventListener("end", (e) => {
    let info = {};
    try {
      info = JSON.parse(e.data);
    } catch {
      info = {};
    }
    close();
    onEnd && onEnd(info.reason || "ended", info.detail || "");
  });
  es.addEventListener("error", () => {
    if (closed) return;
    // CLOSED: the server refused the stream (401, 404); otherwise the browser reconnects.
    if (es.readyState === EventSource.CLOSED) {
      closed = true;
      onStatus && onStatus("failed");
    } else {
      onStatus && onStatus("error");
    }
  });
  return close;
}
