// The viewer: wires the environment picker, the live event stream, replay files, the four views
// and the plots. Its state for tests and the curious is window.viewerState.

import { ApiError, getToken, setToken, listEnvs, describeEnv, getState, frameOfState, watchEnv } from "./api.js";
import { View, VIEWS, buildScene, drawLegend } from "./scene.js";
import { TimePlot, drawSideBars, fmt } from "./plots.js";
import { GROUP_COLOURS } from "./geometry.js";
import { parseReplay, toReplay } from "./replay.js";

const $ = (id) => document.getElementById(id);

/** Samples kept for the live plots, and frames kept for "Save frames". */
const HISTORY = 600;

const state = {
  mode: "live",
  env: null,
  model: null,
  status: "idle",
  connected: false,
  // Where the frame on screen came from: "state" (GET /envs/{id}/state, at once), "stream".
  frameSource: null,
  framesReceived: 0,
  framesDrawn: 0,
  bodiesDrawn: 0,
  musclesDrawn: 0,
  ghostsDrawn: 0,
  plotPoints: 0,
  plotsDrawn: 0,
  lastStep: null,
  episode: null,
  totalSteps: null,
  lastError: null,
  replay: { file: null, trials: 0, trial: 0, frames: 0, frame: 0, playing: false },
};
window.viewerState = state;

let current = null; // the frame on screen
let currentScene = null;
let history = []; // samples for the plots
let recorded = []; // live frames, for "Save frames"
let groups = []; // muscle group names, in order of first appearance
let weights = null; // reward weights of the watched env (or the replay file)
let closeStream = null;
let replay = null; // { doc, frames, index, playing, clock, last }
let envConfig = null;

// ---- Views and plots ------------------------------------------------------------------------

let dirty = false;
const requestDraw = () => {
  if (!dirty) {
    dirty = true;
    requestAnimationFrame(draw);
  }
};

const views = [
  new View($("view-sagittal"), VIEWS.sagittal, requestDraw),
  new View($("view-frontal"), VIEWS.frontal, requestDraw),
  new View($("view-top"), VIEWS.top, requestDraw),
  new View($("view-3d"), VIEWS.orbit, requestDraw),
];

const distancePlot = new TimePlot($("plot-distance"), {
  title: "Distance to target",
  unit: "deg",
  zero: true,
  series: [{ label: "d", colour: "#4fc3f7", get: (s) => s.distance }],
});

function rewardSeries() {
  const w = weights;
  const term = (key, label, colour, wk) => ({
    label: w ? `\u2212${label}` : label.replace(/^w_. /, ""),
    colour,
    get: (s) => (s[key] === null || s[key] === undefined ? null : w ? -w[wk] * s[key] : s[key]),
  });
  return [
    { label: "reward", colour: "#f5f5f5", get: (s) => s.reward },
    term("phi_u", "w_u \u03c6_u", "#4fc3f7", "w_u"),
    term("phi_d", "w_d \u03c6_d", "#f28e2b", "w_d"),
    term("phi_r", "w_r \u03c6_r", "#e15759", "w_r"),
    { label: "bonus", colour: "#3ddc97", get: (s) => s.bonus },
  ];
}

const rewardPlot = new TimePlot($("plot-reward"), { title: "Reward and its terms", zero: true, series: rewardSeries() });

const groupPlot = new TimePlot($("plot-groups"), {
  title: "Mean excitation by muscle group",
  zero: true,
  legendColumns: 5,
  series: [],
});

function setGroups(names) {
  groups = names;
  groupPlot.setSeries(
    names.map((g, i) => ({
      label: g,
      colour: GROUP_COLOURS[i % GROUP_COLOURS.length],
      get: (s) => (s.groups ? s.groups[g] ?? null : null),
    })),
  );
}

/** One plot sample of a frame. */
function sampleOf(frame) {
  const info = frame.info || null;
  const sums = {};
  const counts = {};
  for (const m of frame.muscles || []) {
    const g = m.group || "?";
    sums[g] = (sums[g] || 0) + (Number(m.excitation) || 0);
    counts[g] = (counts[g] || 0) + 1;
  }
  const g = {};
  for (const k of Object.keys(sums)) g[k] = sums[k] / counts[k];
  const num = (v) => (v === null || v === undefined || !Number.isFinite(Number(v)) ? null : Number(v));
  return {
    episode: frame.episode ?? 1,
    step: frame.step,
    distance: info ? num(info.distance) : null,
    reward: num(frame.reward),
    phi_u: info ? num(info.phi_u) : null,
    phi_d: info ? num(info.phi_d) : null,
    phi_r: info ? num(info.phi_r) : null,
    bonus: info ? num(info.bonus) : null,
    groups: g,
  };
}

function groupsOf(frame) {
  const seen = [];
  for (const m of frame.muscles || []) if (!seen.includes(m.group)) seen.push(m.group);
  return seen;
}

function sideRows(frame) {
  const acc = new Map(groups.map((g) => [g, { l: 0, nl: 0, r: 0, nr: 0 }]));
  for (const m of (frame && frame.muscles) || []) {
    const a = acc.get(m.group);
    if (!a) continue;
    const v = Number(m.activation) || 0;
    if (m.side !== "right") { a.l += v; a.nl += 1; }
    if (m.side !== "left") { a.r += v; a.nr += 1; }
  }
  return groups.map((g) => {
    const a = acc.get(g);
    return { label: g, left: a.nl ? a.l / a.nl : null, right: a.nr ? a.r / a.nr : null };
  });
}

function updateReadout() {
  const f = current;
  if (!f) {
    $("readout").textContent = "";
    return;
  }
  const info = f.info;
  const unit = info && info.distance_m !== undefined ? "m" : "\u00b0";
  const parts = [];
  if (state.mode === "live" && state.env !== null) parts.push(["env", `#${state.env}`]);
  parts.push(["episode", f.episode ?? "–"]);
  parts.push(["step", f.step]);
  parts.push(["t", `${Number(f.time).toFixed(2)} s`]);
  if (info) parts.push(["distance", `${fmt(info.distance)}${unit}`]);
  if (f.reward !== null && f.reward !== undefined) parts.push(["reward", fmt(f.reward)]);
  if (f.diverged) parts.push(["", "DIVERGED"]);
  const el = $("readout");
  el.replaceChildren();
  parts.forEach(([k, v], i) => {
    if (i) el.append(" \u00b7 ");
    if (k) el.append(`${k} `);
    const b = document.createElement("b");
    b.textContent = String(v);
    el.append(b);
  });
}

const showOptions = () => ({ muscles: $("show-muscles").checked, ghost: $("show-ghost").checked });

function draw() {
  dirty = false;
  let stats = { bodies: 0, muscles: 0, ghosts: 0 };
  const show = showOptions();
  for (const v of views) {
    const s = v.draw(currentScene, current || {}, show);
    if (s.bodies > stats.bodies) stats = s;
  }
  const cursor = state.mode === "replay" && replay ? replay.index : null;
  const unit = current && current.info && current.info.distance_m !== undefined ? "m" : "deg";
  distancePlot.unit = unit;
  let points = distancePlot.draw(history, { cursor });
  points += rewardPlot.draw(history, { cursor });
  points += groupPlot.draw(history, { cursor });
  drawSideBars($("plot-bars"), sideRows(current), "Activation by muscle group, now");
  state.framesDrawn += current ? 1 : 0;
  state.bodiesDrawn = stats.bodies;
  state.musclesDrawn = stats.muscles;
  state.ghostsDrawn = stats.ghosts;
  state.plotPoints = history.length;
  state.plotsDrawn = points;
  state.lastStep = current ? current.step : null;
  state.episode = current ? current.episode ?? null : null;
  state.totalSteps = current ? current.total_steps ?? null : null;
  updateReadout();
}

function show(frame) {
  if (frame && frame.muscles) {
    const g = groupsOf(frame);
    if (g.join() !== groups.join()) setGroups(g);
  }
  current = frame;
  currentScene = frame ? buildScene(frame) : null;
  const model = frame ? frame.model || state.model : state.model;
  if (model !== state.model) drawLegend($("legend-canvas"), model || undefined);
  state.model = model;
  requestDraw();
}

// ---- Messages and status ----------------------------------------------------------------------

let messageTimer = null;
function message(text, kind = "error") {
  const el = $("message");
  el.textContent = text;
  el.className = kind === "info" ? "info" : "";
  clearTimeout(messageTimer);
  messageTimer = setTimeout(() => el.classList.add("hidden"), 6000);
  if (kind !== "info") state.lastError = text;
}

function setStatus(text, kind = "") {
  state.status = text;
  const el = $("status");
  el.textContent = text;
  el.className = `chip ${kind}`;
}

function askToken(why) {
  $("token-form").classList.remove("hidden");
  $("token-input").focus();
  setStatus(why || "token needed", "bad");
}

// ---- Live -------------------------------------------------------------------------------------

const params = new URLSearchParams(location.search);
let wantedEnv = params.get("env");
// Connect to the newest environment when none is named, until the user picks "(pick one)".
let autoPick = true;
const fps = params.get("fps");

async function refreshEnvs() {
  let envs;
  try {
    envs = await listEnvs();
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) askToken(getToken() ? "token rejected" : "token needed");
    else setStatus("server unreachable", "bad");
    return null;
  }
  $("token-form").classList.add("hidden");
  const sel = $("env-select");
  const keep = state.env !== null ? String(state.env) : wantedEnv;
  sel.replaceChildren();
  const none = document.createElement("option");
  none.value = "";
  none.textContent = envs.length ? "(pick one)" : "(no environments)";
  sel.append(none);
  for (const e of envs) {
    const o = document.createElement("option");
    o.value = String(e.id);
    o.textContent = `#${e.id} ${e.model} \u00b7 ep ${e.episodes} \u00b7 step ${e.step}`;
    sel.append(o);
  }
  if (keep && envs.some((e) => String(e.id) === keep)) sel.value = keep;
  else if (state.env !== null) {
    // The watched env is gone; keep its last frame on screen.
    const o = document.createElement("option");
    o.value = String(state.env);
    o.textContent = `#${state.env} (gone)`;
    sel.append(o);
    sel.value = String(state.env);
  }
  if (state.mode === "live" && state.env === null && sel.value) connect(Number(sel.value));
  else if (state.mode === "live" && state.env === null && !wantedEnv && autoPick && envs.length) {
    sel.value = String(envs[envs.length - 1].id);
    connect(envs[envs.length - 1].id);
  } else if (state.mode === "live" && state.env === null && wantedEnv) {
    setStatus(`#${wantedEnv} not found`, "bad");
  } else if (state.mode === "live" && state.env === null) {
    setStatus("no environment", "");
  }
  return envs;
}

function disconnect() {
  if (closeStream) closeStream();
  closeStream = null;
  state.connected = false;
}

function connect(id) {
  disconnect();
  state.env = id;
  wantedEnv = String(id);
  history = [];
  recorded = [];
  weights = null;
  envConfig = null;
  rewardPlot.setSeries(rewardSeries());
  show(null);
  setStatus(`connecting to #${id}`);
  state.frameSource = null;
  let streamed = false; // a stream frame arrived: the state fetched below is older, drop it
  const watching = () => state.env === id && state.mode === "live" && closeStream === thisStream;
  // The current state at once (the stream's first frame may take a while, e.g. through a
  // proxy that buffers), then the stream takes over.
  Promise.all([describeEnv(id), getState(id)])
    .then(([d, snap]) => {
      envConfig = d.config || null;
      weights = (d.config && d.config.weights) || null;
      rewardPlot.setSeries(rewardSeries());
      if (watching() && !streamed) {
        addFrame(id, frameOfState(id, d, snap));
        state.frameSource = "state";
        if (!state.connected) setStatus(`#${id} (stream connecting\u2026)`);
      }
      requestDraw();
    })
    .catch(() => {});
  const thisStream = watchEnv(id, {
    fps,
    onFrame: (frame) => {
      if (state.env !== id || state.mode !== "live") return;
      streamed = true;
      state.framesReceived += 1;
      state.connected = true;
      state.frameSource = "stream";
      setStatus(`live #${id}`, "ok");
      addFrame(id, frame);
    },
    onEnd: (reason, detail) => {
      state.connected = false;
      setStatus(reason === "deleted" ? `#${id} deleted` : `stream ended (${reason})`, "bad");
      if (detail && reason !== "deleted") message(detail);
    },
    onStatus: (s) => {
      if (s === "error") {
        state.connected = false;
        setStatus("reconnecting\u2026", "bad");
      } else if (s === "failed") {
        state.connected = false;
        // Find out why (EventSource does not say): 401 or 404?
        describeEnv(id)
          .then(() => setStatus("stream failed", "bad"))
          .catch((err) => {
            if (err.status === 401) askToken("token needed");
            else if (err.status === 404) setStatus(`#${id} not found`, "bad");
            else setStatus("stream failed", "bad");
          });
      }
    },
  });
  closeStream = thisStream;
}

/** Put `frame` of environment `id` on screen, in the plots' history and in the recording. */
function addFrame(id, frame) {
  const opt = $("env-select").selectedOptions[0];
  if (opt && opt.value === String(id)) {
    opt.textContent = `#${id} ${frame.model} \u00b7 ep ${frame.episode} \u00b7 step ${frame.step}`;
  }
  // The same step again (its info completed, a state set, the stream after the state): replace.
  const sample = sampleOf(frame);
  const prev = history[history.length - 1];
  const same = prev && prev.episode === sample.episode && prev.step === sample.step;
  if (same) {
    history[history.length - 1] = sample;
    recorded[recorded.length - 1] = frame;
  } else {
    history.push(sample);
    recorded.push(frame);
  }
  if (history.length > HISTORY) history.splice(0, history.length - HISTORY);
  if (recorded.length > HISTORY) recorded.splice(0, recorded.length - HISTORY);
  show(frame);
}

function saveFrames() {
  if (!recorded.length) {
    message("No frames received yet.");
    return;
  }
  const doc = toReplay(recorded, { model: state.model, config: envConfig });
  const blob = new Blob([JSON.stringify(doc)], { type: "application/json" });
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = `episode-env${state.env}.json`;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// ---- Replay -----------------------------------------------------------------------------------

function loadReplayText(text, name) {
  let doc;
  try {
    doc = parseReplay(text);
  } catch (err) {
    message(`${name}: ${err.message}`);
    return false;
  }
  replay = { doc, frames: [], index: 0, playing: false, clock: 0, last: 0 };
  weights = (doc.config && doc.config.weights) || null;
  rewardPlot.setSeries(rewardSeries());
  const sel = $("trial-select");
  sel.replaceChildren();
  doc.trials.forEach((t, i) => {
    const o = document.createElement("option");
    o.value = String(i);
    o.textContent = `${t.name} (${t.frames.length} frames)`;
    sel.append(o);
  });
  state.replay.file = name;
  state.replay.trials = doc.trials.length;
  selectTrial(0);
  message(`${name}: ${doc.trials.length} trial(s)`, "info");
  return true;
}

function selectTrial(i) {
  if (!replay) return;
  const t = replay.doc.trials[i];
  replay.frames = t.frames;
  replay.index = 0;
  history = t.frames.map(sampleOf);
  $("scrub").max = String(Math.max(0, t.frames.length - 1));
  state.replay.trial = i;
  state.replay.frames = t.frames.length;
  setPlaying(false);
  setReplayFrame(0);
}

function setReplayFrame(i) {
  if (!replay || !replay.frames.length) return;
  replay.index = Math.max(0, Math.min(replay.frames.length - 1, i));
  replay.clock = Number(replay.frames[replay.index].time) || 0;
  $("scrub").value = String(replay.index);
  $("replay-pos").textContent = `frame ${replay.index + 1} / ${replay.frames.length}`;
  state.replay.frame = replay.index;
  show(replay.frames[replay.index]);
}

function setPlaying(on) {
  if (!replay) return;
  if (on && replay.index >= replay.frames.length - 1) setReplayFrame(0);
  replay.playing = on;
  state.replay.playing = on;
  $("play").textContent = on ? "\u23F8" : "\u25B6";
  if (on) {
    replay.last = performance.now();
    requestAnimationFrame(tick);
  }
}

function tick(now) {
  if (!replay || !replay.playing || state.mode !== "replay") return;
  const speed = Number($("speed").value) || 1;
  replay.clock += ((now - replay.last) / 1000) * speed;
  replay.last = now;
  const frames = replay.frames;
  let i = replay.index;
  while (i + 1 < frames.length && Number(frames[i + 1].time) <= replay.clock) i += 1;
  if (i !== replay.index) {
    const clock = replay.clock;
    setReplayFrame(i);
    replay.clock = clock;
  }
  if (i >= frames.length - 1) {
    setPlaying(false);
    return;
  }
  requestAnimationFrame(tick);
}

// ---- Modes and controls -----------------------------------------------------------------------

function setMode(mode, { pick = false } = {}) {
  if (state.mode === mode) return;
  state.mode = mode;
  $("mode-live").classList.toggle("active", mode === "live");
  $("mode-replay").classList.toggle("active", mode === "replay");
  $("live-controls").classList.toggle("hidden", mode !== "live");
  $("replay-controls").classList.toggle("hidden", mode !== "replay");
  if (mode === "replay") {
    disconnect();
    state.env = null;
    history = replay ? replay.frames.map(sampleOf) : [];
    show(replay && replay.frames.length ? replay.frames[replay.index] : null);
    if (!replay && pick) $("replay-file").click();
  } else {
    setPlaying(false);
    history = [];
    show(null);
    const sel = $("env-select").value;
    if (sel) connect(Number(sel));
    else refreshEnvs();
  }
}

$("mode-live").addEventListener("click", () => setMode("live"));
$("mode-replay").addEventListener("click", () => setMode("replay", { pick: true }));
$("env-select").addEventListener("change", (e) => {
  const v = e.target.value;
  if (v) connect(Number(v));
  else {
    wantedEnv = null;
    autoPick = false;
    disconnect();
    state.env = null;
    history = [];
    show(null);
    setStatus("idle");
  }
});
$("env-refresh").addEventListener("click", () => refreshEnvs());
$("show-muscles").addEventListener("change", requestDraw);
$("show-ghost").addEventListener("change", requestDraw);
$("record-save").addEventListener("click", saveFrames);
$("replay-file").addEventListener("change", async (e) => {
  const file = e.target.files && e.target.files[0];
  if (!file) return;
  if (state.mode !== "replay") setMode("replay");
  loadReplayText(await file.text(), file.name);
});
$("trial-select").addEventListener("change", (e) => selectTrial(Number(e.target.value)));
$("play").addEventListener("click", () => setPlaying(!(replay && replay.playing)));
$("scrub").addEventListener("input", (e) => {
  setPlaying(false);
  setReplayFrame(Number(e.target.value));
});
$("token-button").addEventListener("click", () => {
  const f = $("token-form");
  f.classList.toggle("hidden");
  if (!f.classList.contains("hidden")) $("token-input").focus();
});
$("token-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  setToken($("token-input").value.trim());
  $("token-input").value = "";
  const envs = await refreshEnvs();
  if (envs && state.mode === "live") {
    const sel = $("env-select").value;
    if (sel) connect(Number(sel));
  }
});
document.addEventListener("keydown", (e) => {
  if (state.mode !== "replay" || !replay || e.target.tagName === "INPUT" || e.target.tagName === "SELECT") return;
  if (e.key === " ") {
    e.preventDefault();
    setPlaying(!replay.playing);
  } else if (e.key === "ArrowRight") setReplayFrame(replay.index + 1);
  else if (e.key === "ArrowLeft") setReplayFrame(replay.index - 1);
});

new ResizeObserver(() => {
  drawLegend($("legend-canvas"), state.model || undefined);
  requestDraw();
}).observe(document.querySelector("main"));

// For tests and scripts: load a replay from text, as the file input would.
window.viewerLoadReplay = (text, name = "replay.json") => {
  setMode("replay");
  return loadReplayText(text, name);
};

setInterval(() => {
  if (state.mode === "live" && document.visibilityState === "visible") refreshEnvs();
}, 5000);

drawLegend($("legend-canvas"));
requestDraw();
if (params.get("mode") === "replay") setMode("replay");
else refreshEnvs();
