// GroundGazer dashboard: runs, a form to start one, and the selected run's live panel.
// Data: REST for runs, history (paged) and stats; WS /ws/poses for live poses (reconnecting,
// history refetched after a gap); live.jpg polled a few times a second while the run is live.

import { api, ApiError, fetchPoses, getToken, setToken } from "./js/api.js";
import { FloorPlot } from "./js/floorplot.js";
import { LiveSocket } from "./js/live.js";
import { $, renderRunDetails, renderRunHead, renderRuns, renderScore, renderTiles } from "./js/panels.js";
import { PoseStore, STATUSES, STATUS_COLORS } from "./js/store.js";
import { TimeSeries } from "./js/timeseries.js";

const RUNS_POLL_MS = 3000;
const STATS_POLL_MS = 1000;
const LIVE_IMAGE_MS = 250; // about 4 frames a second
const SCORE_POLL_MS = 15000;

const state = {
  runs: [],
  runId: null,
  run: null,
  loading: false,
  pending: [], // live poses that arrived while the history was loading
  abort: null,
  seq: 0, // bumps when the selection changes; stale async work checks it
  historyMs: null,
};

const store = new PoseStore();
const floorPlot = new FloorPlot($("floor-canvas"), store, {
  readout: $("floor-readout"),
  onUserPan: () => { $("follow-toggle").checked = false; floorPlot.follow = false; },
});
const series = new TimeSeries($("series-canvas"), store);

const socket = new LiveSocket({
  onMessage: handleMessage,
  onState: (s) => { $("conn").dataset.state = s; $("conn-text").textContent = s === "open" ? "live" : s; },
  onOpen: (reconnected) => { if (reconnected) catchUp(); },
});

// For tests and curious people: draw times, the store, the state.
window.gg = {
  store, floorPlot, series, state, socket,
  drawStats: () => ({ floor: floorPlot.stats.toJSON(), series: series.stats.toJSON(), historyMs: state.historyMs, rows: store.length }),
};

// ----------------------------------------------------------------------------- drawing
let tilesPending = false;
function redraw() {
  floorPlot.keepInView();
  floorPlot.requestDraw();
  series.requestDraw();
  if (!tilesPending) {
    tilesPending = true;
    requestAnimationFrame(() => {
      tilesPending = false;
      renderTiles(store, state.run);
      if (!state.loading) $("series-note").textContent = `${store.length.toLocaleString()} frames`;
    });
  }
}

function renderLegend() {
  $("legend").replaceChildren(...STATUSES.filter((s) => s !== "unreadable").map((s) => {
    const span = document.createElement("span");
    const swatch = document.createElement("i");
    swatch.style.background = STATUS_COLORS[s];
    span.append(swatch, s);
    return span;
  }));
}

// ----------------------------------------------------------------------------- runs
async function refreshRuns() {
  try {
    const page = await api.get("/api/runs?limit=200");
    state.runs = (page && page.data) || [];
  } catch (err) {
    if (!(err instanceof ApiError)) throw err;
    return; // the connection indicator and the next poll say enough
  }
  $("runs-count").textContent = state.runs.length ? `${state.runs.length}` : "";
  $("runs-empty").hidden = state.runs.length > 0;
  renderRuns($("runs-list"), state.runs, state.runId, selectRun);
  if (state.runId === null && state.runs.length) {
    const running = state.runs.find((r) => r.status === "running");
    selectRun((running || state.runs[0]).id);
    return;
  }
  const mine = state.runs.find((r) => r.id === state.runId);
  if (mine && state.run && mine.status !== state.run.status) refreshRun();
}

async function refreshRun() {
  const id = state.runId;
  if (id === null) return;
  try {
    const run = await api.get(`/api/runs/${id}`);
    if (id !== state.runId) return;
    const wasRunning = state.run && state.run.status === "running";
    state.run = run;
    renderRunHead(run);
    renderTiles(store, run);
    renderRunDetails($("run-details"), run, store);
    if (run.status === "running") { socket.follow(id); startLiveImage(); }
    else if (wasRunning) {
      settleAfterEnd();
      stopLiveImage(true);
      $("camera-note").textContent = `run ${run.status}: the last live frame`;
    }
  } catch (err) {
    if (err instanceof ApiError && err.status === 404 && id === state.runId) {
      state.runId = null; state.run = null; renderRunHead(null);
    }
  }
}

async function selectRun(id) {
  if (id === state.runId && state.run) return;
  state.seq++;
  const seq = state.seq;
  if (state.abort) state.abort.abort();
  state.abort = new AbortController();
  state.runId = id;
  state.run = null;
  state.pending = [];
  history.replaceState(null, "", `#run=${id}`);
  store.clear();
  renderRuns($("runs-list"), state.runs, id, selectRun);
  $("score-card").hidden = true;
  scoreKey = null;
  renderRunDetails($("run-details"), null, store);
  stopLiveImage(false);
  socket.close();
  floorPlot.follow = $("follow-toggle").checked = true;
  let run;
  try {
    run = await api.get(`/api/runs/${id}`, { signal: state.abort.signal });
  } catch (err) {
    if (seq === state.seq) renderRunHead(null);
    return;
  }
  if (seq !== state.seq) return;
  state.run = run;
  renderRunHead(run);
  renderRunDetails($("run-details"), run, store);
  loadFloor(id, seq);
  if (run.status === "running") socket.follow(id);
  await loadHistory(id, seq);
  if (seq !== state.seq) return;
  if (run.status === "running") startLiveImage();
  else {
    $("camera-note").textContent = `run ${run.status}: no frames kept`;
    showLastFrame(id);
  }
  loadScore(id, seq);
}

async function loadFloor(id, seq) {
  try {
    const floor = await api.get(`/api/runs/${id}/floor`);
    if (seq === state.seq) floorPlot.setFloor(floor);
  } catch {
    if (seq === state.seq) { floorPlot.floor = null; floorPlot.fit(); }
  }
}

async function loadHistory(id, seq) {
  state.loading = true;
  const t0 = performance.now();
  const fresh = new PoseStore(4096);
  try {
    await fetchPoses(id, {
      signal: state.abort.signal,
      onPage: (rows, { offset, total }) => {
        if (seq !== state.seq) return;
        fresh.upsert(rows);
        store.adopt(fresh);
        $("series-note").textContent = offset + rows.length < total ? `loading ${(offset + rows.length).toLocaleString()} / ${total.toLocaleString()}` : "";
        if (!floorPlot.floor && !floorPlot.fitted) floorPlot.fit();
        redraw();
      },
    });
  } catch (err) {
    if (err && err.name === "AbortError") return;
  } finally {
    if (seq === state.seq) state.loading = false;
  }
  if (seq !== state.seq) return;
  state.historyMs = performance.now() - t0;
  // Live poses that arrived during the load; the frames between the two were not flushed to the
  // database yet when the history was read: fetch them a moment later.
  const pending = state.pending.filter((p) => p.frame > store.lastFrame);
  state.pending = [];
  if (pending.length && pending[0].frame > store.lastFrame + 1) noteGap(store.lastT, pending[0].t);
  store.upsert(pending);
  renderRunDetails($("run-details"), state.run, store);
  $("series-note").textContent = `${store.length.toLocaleString()} frames`;
  redraw();
}

/** Fetch the poses from the newest one the page has on (the stream may have missed some). */
async function fetchSince(id, seq) {
  try {
    await fetchPoses(id, {
      start: store.lastT,
      onPage: (rows) => { if (seq === state.seq) { store.upsert(rows); redraw(); } },
    });
  } catch { /* the next reconnect tries again */ }
}

/** After a reconnect: fetch what the stream missed, then the run's state. */
async function catchUp() {
  const id = state.runId, seq = state.seq;
  if (id === null || state.loading) return;
  await fetchSince(id, seq);
  if (seq === state.seq) refreshRun();
}

/** A run that ended: its last poses reach the database a moment later (the recorder writes in
 * batches), so fetch until the page has a row for every frame the run counted. */
async function settleAfterEnd() {
  const id = state.runId, seq = state.seq;
  for (let attempt = 0; attempt < 8 && !state.loading; attempt++) {
    await fetchSince(id, seq);
    if (seq !== state.seq) return;
    let run = null;
    try { run = await api.get(`/api/runs/${id}`); } catch { return; }
    if (seq !== state.seq) return;
    state.run = run;
    renderRunDetails($("run-details"), run, store);
    if (store.length >= (run.frames ?? 0)) return;
    if (attempt >= 2) { await reloadHistory(); return; } // a hole in the middle: read it all again
    await new Promise((resolve) => setTimeout(resolve, 750));
  }
}

// Frames the stream skipped (a reconnect, or the server dropping messages for a slow tab) are
// fetched from the history once the recorder has written them (it flushes every ~0.5 s).
const GAP_FILL_DELAY_MS = 1200;
let gaps = [];
let gapTimer = null;

function noteGap(t0, t1) {
  gaps.push([t0, t1, state.seq]);
  if (gapTimer === null) gapTimer = setTimeout(fillGaps, GAP_FILL_DELAY_MS);
}

async function fillGaps() {
  gapTimer = null;
  const todo = gaps;
  gaps = [];
  for (const [t0, t1, seq] of todo) {
    if (seq !== state.seq) continue;
    try {
      const range = t0 === null ? `end=${t1}` : `start=${t0}&end=${t1}`;
      const page = await api.get(`/api/runs/${state.runId}/poses?${range}&limit=100000`);
      if (seq === state.seq && page && page.data) { store.upsert(page.data); redraw(); }
    } catch { /* the next gap or reconnect tries again */ }
  }
}

async function reloadHistory() {
  const id = state.runId, seq = state.seq;
  if (id === null) return;
  const fresh = new PoseStore(Math.max(4096, store.length));
  try {
    await fetchPoses(id, { onPage: (rows) => fresh.upsert(rows) });
  } catch { return; }
  if (seq !== state.seq) return;
  // Keep live poses newer than the reloaded history.
  const tail = [];
  for (let i = 0; i < store.length; i++) {
    if (store.frame[i] > fresh.lastFrame) tail.push(store.row(i));
  }
  fresh.upsert(tail);
  store.adopt(fresh);
  redraw();
}

function handleMessage(msg) {
  if (msg.run_id !== undefined && msg.run_id !== state.runId) return;
  const type = msg.type || "pose";
  if (type === "pose") {
    if (state.loading) { state.pending.push(msg); return; }
    if (msg.frame > store.lastFrame + 1) noteGap(store.lastT, msg.t); // (an empty store: lastFrame -1)
    store.upsert([msg]);
    redraw();
  } else if (type === "reanchor") {
    reloadHistory();
  } else if (type === "event") {
    // A camera that drops out and comes back: say so where the picture is.
    if (msg.kind === "disconnected" || msg.kind === "reconnected") $("camera-note").textContent = `${msg.kind}: ${msg.message || ""}`;
  } else if (type === "run") {
    if (state.run) {
      Object.assign(state.run, msg.status ? { status: msg.status } : {}, msg.error ? { error: msg.error } : {});
      renderRunHead(state.run);
    }
    refreshRun();
    refreshRuns();
  }
}

// ----------------------------------------------------------------------------- live image
let imageTimer = null;
let imageSeq = 0;
let imageUrl = null;

function setImage(blob) {
  const img = $("live-image");
  if (imageUrl) URL.revokeObjectURL(imageUrl);
  imageUrl = blob ? URL.createObjectURL(blob) : null;
  img.hidden = !blob;
  $("live-placeholder").hidden = !!blob;
  if (blob) img.src = imageUrl; else img.removeAttribute("src");
}

async function fetchImage(url) {
  const response = await fetch(url, { cache: "no-store" });
  if (!response.ok) return null;
  const blob = await response.blob();
  return blob.size ? blob : null;
}

function startLiveImage() {
  if (imageTimer !== null) return;
  const mySeq = ++imageSeq;
  const id = state.runId;
  $("camera-note").textContent = "latest frame with detections";
  const step = async () => {
    if (mySeq !== imageSeq) return;
    let delay = LIVE_IMAGE_MS;
    if (document.hidden) delay = 1000;
    else if (store.length === 0) delay = 500; // no frame processed yet: nothing to show (and no 404 to log)
    else {
      try {
        const blob = await fetchImage(`/api/runs/${id}/live.jpg?ts=${Date.now()}`);
        if (mySeq !== imageSeq) return;
        if (blob) setImage(blob); else delay = 1000;
      } catch { delay = 2000; }
    }
    imageTimer = setTimeout(step, delay);
  };
  imageTimer = setTimeout(step, 0);
}

function stopLiveImage(keep) {
  imageSeq++;
  clearTimeout(imageTimer);
  imageTimer = null;
  if (!keep) setImage(null);
}

/** A finished run: its last kept frame, if the server has one. */
async function showLastFrame(id) {
  try {
    const frames = await api.get(`/api/runs/${id}/frames?limit=1&offset=0`);
    const count = frames && frames.count;
    if (!count) return;
    const last = await api.get(`/api/runs/${id}/frames?limit=1&offset=${count - 1}`);
    const record = last && last.data && last.data[0];
    if (!record || id !== state.runId) return;
    const blob = await fetchImage(record.url || `/api/runs/${id}/frames/${record.frame}.jpg`);
    if (blob && id === state.runId) { setImage(blob); $("camera-note").textContent = `kept frame ${record.frame}`; }
  } catch { /* no kept frames */ }
}

// ----------------------------------------------------------------------------- score
let scoreKey = null;
async function loadScore(id, seq) {
  try {
    const score = await api.get(`/api/runs/${id}/score`);
    if (seq !== state.seq) return;
    const key = `${id}:${score.n_labels}:${JSON.stringify(score.table)}`;
    if (key === scoreKey) return; // unchanged: keep the figure, do not make the server draw it again
    scoreKey = key;
    const shown = renderScore($("score-body"), score);
    $("score-card").hidden = !shown;
    $("score-link").href = `/score?run=${id}`;
  } catch {
    if (seq === state.seq) { $("score-card").hidden = true; scoreKey = null; }
  }
}

// ----------------------------------------------------------------------------- form
function bindForm() {
  const form = $("run-form");
  const error = $("form-error");
  const tokenInput = $("token-input");
  tokenInput.value = getToken();
  tokenInput.addEventListener("change", () => setToken(tokenInput.value.trim()));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const data = new FormData(form);
    const body = {};
    for (const key of ["source", "rig", "floor", "name"]) {
      const value = String(data.get(key) || "").trim();
      if (value) body[key] = value;
    }
    if (!body.source) { showFormError("Give a source: sim, camera:N, a video file or an image folder."); return; }
    setToken(String(data.get("token") || "").trim());
    const button = $("start-button");
    button.disabled = true;
    button.textContent = "Starting…";
    try {
      const run = await api.post("/api/runs", body);
      error.hidden = true;
      form.reset();
      tokenInput.value = getToken();
      await refreshRuns();
      if (run && run.id !== undefined) selectRun(run.id);
    } catch (err) {
      showFormError(err instanceof ApiError
        ? (err.status === 401 || err.status === 403 ? `${err.message}\nSet the access token below.` : err.message)
        : String(err));
      if (err instanceof ApiError && (err.status === 401 || err.status === 403)) form.querySelector("details.advanced").open = true;
    } finally {
      button.disabled = false;
      button.textContent = "Start run";
    }
  });
  function showFormError(text) { error.textContent = text; error.hidden = false; }

  $("stop-button").addEventListener("click", async () => {
    const id = state.runId;
    const button = $("stop-button");
    button.disabled = true;
    try {
      await api.post(`/api/runs/${id}/stop`);
    } catch (err) {
      $("run-error").hidden = false;
      $("run-error").textContent = err.message;
    } finally {
      button.disabled = false;
    }
    await refreshRun();
    refreshRuns();
  });
}

// ----------------------------------------------------------------------------- viser
const VISER_OPEN_KEY = "groundgazer.viserOpen";

async function setupViser() {
  const card = $("viser-card"), wrap = $("viser-wrap"), toggle = $("viser-toggle"), open = $("viser-open");
  let info;
  try { info = await api.get("/api/viser"); } catch { info = null; }
  if (!info || !info.enabled) {
    $("viser-note").textContent = "";
    wrap.textContent = info ? "The 3D view is turned off on this server (GG_VISER_ENABLED=false)." : "The 3D view is not available on this server.";
    wrap.classList.add("off");
    toggle.hidden = true;
    return;
  }
  const url = `${location.protocol}//${location.hostname}:${info.port}/`;
  open.href = url;
  open.hidden = false;
  $("viser-note").textContent = "viser · follows the newest running run; replay finished runs with its time slider";
  const show = (visible) => {
    card.classList.toggle("collapsed", !visible);
    toggle.textContent = visible ? "Hide" : "Show";
    try { localStorage.setItem(VISER_OPEN_KEY, visible ? "1" : "0"); } catch { /* ignore */ }
    if (visible && !wrap.querySelector("iframe")) {
      const frame = document.createElement("iframe");
      frame.src = url;
      frame.title = "viser 3D view";
      frame.loading = "lazy";
      // the viser page is a large script and WebGL (software-rendered on many lab PCs): say so
      // until it has loaded, and a moment more while it connects and receives the scene
      const veil = document.createElement("div");
      veil.className = "viser-loading";
      veil.innerHTML = `<span class="spinner"></span><span>Loading the 3D view… (software WebGL can take up to a minute)</span>`;
      frame.addEventListener("load", () => setTimeout(() => veil.remove(), 1500), { once: true });
      wrap.classList.add("has-loading");
      wrap.replaceChildren(frame, veil);
    }
  };
  let stored = null;
  try { stored = localStorage.getItem(VISER_OPEN_KEY); } catch { /* ignore */ }
  show(stored !== "0");
  toggle.addEventListener("click", () => show(card.classList.contains("collapsed")));
}

// ----------------------------------------------------------------------------- start
function start() {
  renderLegend();
  renderRunHead(null);
  renderTiles(store, null);
  bindForm();
  $("fit-button").addEventListener("click", () => floorPlot.fit());
  $("follow-toggle").addEventListener("change", (e) => { floorPlot.follow = e.target.checked; redraw(); });
  const fromHash = /run=(\d+)/.exec(location.hash);
  if (fromHash) selectRun(Number(fromHash[1]));
  refreshRuns();
  setInterval(refreshRuns, RUNS_POLL_MS);
  setInterval(() => { if (state.run && state.run.status === "running" && !document.hidden) refreshRun(); }, STATS_POLL_MS);
  setInterval(() => { if (state.runId !== null && !document.hidden) loadScore(state.runId, state.seq); }, SCORE_POLL_MS);
  setupViser();
}

start();
