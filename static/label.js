// GroundGazer labeler: click the crosshair centre (P5) and three corners of its square (P1, P2, P3).
//
// Coordinates: image pixels follow OpenCV (the centre of the top-left pixel is (0, 0)); the raster
// pixel i covers [i - 0.5, i + 0.5].  On screen: x = tx + (u + 0.5) * scale.  Clicks are kept in the
// shown view's pixels for drawing and in RAW-frame pixels (converted by the server, exact) for
// storage, whatever view was shown.  Blind mode: the estimate is never shown before submitting.

const POINTS = [
  { key: "P5", color: "#22c55e", prompt: "Click the crosshair centre (P5)", hint: "crosshair centre" },
  { key: "P1", color: "#f59e0b", prompt: "Click a corner of its square (P1)", hint: "a corner of the crosshair's square" },
  { key: "P2", color: "#ef4444", prompt: "Click the next corner along the x-direction line (P2)", hint: "next corner along the x-direction line" },
  { key: "P3", color: "#38bdf8", prompt: "Click the next corner along the other edge (P3)", hint: "next corner along the other edge" },
];
const VIEWS = ["raw", "undistorted", "topdown"];
const VIEW_NAMES = { raw: "raw", undistorted: "undistorted", topdown: "top-down" };
const MAX_SCALE = 64; // screen px per image px
const HIGH_ZOOM = 4; // from here on arrows nudge by 0.1 px
const HIT_RADIUS = 10; // screen px
const TOKEN_KEY = "groundgazer.apiToken"; // shared with the dashboard
const NAME_KEY = "groundgazer.annotator";

const $ = (id) => document.getElementById(id);

// ------------------------------------------------------------------------------------------- API
function storedToken() {
  try { return localStorage.getItem(TOKEN_KEY) || ""; } catch { return ""; }
}

/** fetch JSON; resolves {ok, status, data} (never throws for HTTP errors). */
async function call(method, path, body, extraHeaders = {}) {
  const headers = { Accept: "application/json", ...extraHeaders };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const token = storedToken();
  if (token && method !== "GET") headers.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body), cache: "no-store" });
  } catch {
    return { ok: false, status: 0, data: { detail: "The server cannot be reached." } };
  }
  let data = null;
  try { data = await response.json(); } catch { data = null; }
  return { ok: response.ok, status: response.status, data };
}

function reason(data, fallback) {
  const detail = data && data.detail;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) return detail.map((d) => `${(d.loc || []).filter((p) => p !== "body").join(".")}: ${d.msg}`).join("; ");
  return fallback;
}

// ----------------------------------------------------------------------------------------- state
const state = {
  runId: null,
  annotator: "",
  frame: null, // {frame, t, image_url, views, labels, counts?}
  view: "raw",
  image: null,
  imageSize: [0, 0],
  scale: 1,
  tx: 0,
  ty: 0,
  points: POINTS.map(() => ({ raw: null, view: null, seq: 0 })),
  selected: 0,
  armed: 0, // index the next click places, or null
  history: [],
  future: [],
  skip: new Set(),
  editing: null, // {id, version} of this annotator's label on the frame
  lastResult: null,
  revealed: false,
  pending: new Set(),
  cursor: null, // {x, y} screen px inside the viewer
  drag: null,
  lastNudge: { at: 0, index: -1 },
  loadToken: 0,
  shownFrame: null, // the frame whose image is on screen
  viewToken: 0,
  submitting: false,
  shownView: null, // the view of the image on screen (state.view may be on its way)
};

// Measured in the page, read by the browser test: ms from asking for the next frame to its first draw.
window.labelerStats = { nextFrameMs: [], submitMs: [], drawMs: [] };
// Read-only view of the viewer for tests and debugging: where image pixels are on the canvas.
window.labeler = {
  transform: () => ({ scale: state.scale, tx: state.tx, ty: state.ty, view: state.shownView, frame: state.shownFrame }),
  rawPoints: () => state.points.map((p) => p.raw),
  busy: () => state.pending.size > 0,
};

// ------------------------------------------------------------------------------------ coordinates
const viewerEl = $("viewer");
const canvas = $("canvas");
const ctx = canvas.getContext("2d");
const loupe = $("loupe");
const loupeCtx = loupe.getContext("2d");

function toScreen([u, v]) {
  return [state.tx + (u + 0.5) * state.scale, state.ty + (v + 0.5) * state.scale];
}

function toImage(x, y) {
  return [(x - state.tx) / state.scale - 0.5, (y - state.ty) / state.scale - 0.5];
}

function viewerSize() {
  return [viewerEl.clientWidth, viewerEl.clientHeight];
}

function fitScale() {
  const [cw, ch] = viewerSize();
  const [w, h] = state.imageSize;
  return w && h ? Math.min(cw / w, ch / h) * 0.98 : 1;
}

function fit(points = null) {
  const [cw, ch] = viewerSize();
  const [w, h] = state.imageSize;
  if (!w) return;
  let box = [-0.5, -0.5, w - 0.5, h - 0.5];
  if (points && points.length) {
    const us = points.map((p) => p[0]);
    const vs = points.map((p) => p[1]);
    const pad = Math.max(40, 0.35 * Math.max(Math.max(...us) - Math.min(...us), Math.max(...vs) - Math.min(...vs)));
    box = [Math.min(...us) - pad, Math.min(...vs) - pad, Math.max(...us) + pad, Math.max(...vs) + pad];
  }
  state.scale = Math.min(MAX_SCALE, Math.min(cw / (box[2] - box[0]), ch / (box[3] - box[1])) * 0.98);
  state.tx = cw / 2 - ((box[0] + box[2]) / 2 + 0.5) * state.scale;
  state.ty = ch / 2 - ((box[1] + box[3]) / 2 + 0.5) * state.scale;
  draw();
}

function zoomAt(x, y, factor) {
  const next = Math.min(MAX_SCALE, Math.max(fitScale() * 0.5, state.scale * factor));
  const [u, v] = toImage(x, y);
  state.scale = next;
  state.tx = x - (u + 0.5) * next;
  state.ty = y - (v + 0.5) * next;
  draw();
}

// ---------------------------------------------------------------------------------------- drawing
function resizeCanvas() {
  const dpr = window.devicePixelRatio || 1;
  const [cw, ch] = viewerSize();
  canvas.width = Math.round(cw * dpr);
  canvas.height = Math.round(ch * dpr);
}

function drawImageRegion(target, scale, tx, ty, width, height) {
  // Only the visible source pixels, with whole-pixel source bounds: exact pixel placement at any zoom.
  const img = state.image;
  const [w, h] = state.imageSize;
  const sx0 = Math.max(0, Math.floor(-tx / scale));
  const sy0 = Math.max(0, Math.floor(-ty / scale));
  const sx1 = Math.min(w, Math.ceil((width - tx) / scale));
  const sy1 = Math.min(h, Math.ceil((height - ty) / scale));
  if (sx1 <= sx0 || sy1 <= sy0) return null;
  target.imageSmoothingEnabled = scale < 1;
  target.drawImage(img, sx0, sy0, sx1 - sx0, sy1 - sy0, tx + sx0 * scale, ty + sy0 * scale, (sx1 - sx0) * scale, (sy1 - sy0) * scale);
  return [sx0, sy0, sx1, sy1];
}

function draw() {
  const started = performance.now();
  drawFrame();
  const stats = window.labelerStats.drawMs;
  stats.push(performance.now() - started);
  if (stats.length > 500) stats.shift();
}

function drawFrame() {
  const dpr = window.devicePixelRatio || 1;
  const [cw, ch] = viewerSize();
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = "#0b1020";
  ctx.fillRect(0, 0, cw, ch);
  if (state.image) {
    const region = drawImageRegion(ctx, state.scale, state.tx, state.ty, cw, ch);
    if (region && state.scale >= 14) drawPixelGrid(ctx, region, state.scale, state.tx, state.ty, cw, ch);
    drawPoints(ctx, toScreen, state.scale);
  }
  drawCursor();
  drawLoupe();
  updateHud();
}

function drawPixelGrid(target, [sx0, sy0, sx1, sy1], scale, tx, ty, cw, ch) {
  target.save();
  target.strokeStyle = "rgba(255, 255, 255, 0.10)";
  target.lineWidth = 1;
  target.beginPath();
  for (let i = sx0; i <= sx1; i++) {
    const x = Math.round(tx + i * scale) + 0.5;
    target.moveTo(x, Math.max(0, ty + sy0 * scale));
    target.lineTo(x, Math.min(ch, ty + sy1 * scale));
  }
  for (let j = sy0; j <= sy1; j++) {
    const y = Math.round(ty + j * scale) + 0.5;
    target.moveTo(Math.max(0, tx + sx0 * scale), y);
    target.lineTo(Math.min(cw, tx + sx1 * scale), y);
  }
  target.stroke();
  target.restore();
}

function drawPoints(target, project, scale) {
  const shown = state.points.map((p) => (p.view ? project(p.view) : null));
  const [p5, p1, p2, p3] = shown;
  target.save();
  target.lineWidth = 1.5;
  if (p1 && p2) drawEdge(target, p1, p2, POINTS[2].color, true);
  if (p1 && p3) drawEdge(target, p1, p3, POINTS[3].color, false);
  if (p1 && p2 && p3) {
    // the square's fourth corner implied by the three clicks (a shape check for the eye)
    const p4 = [p2[0] + p3[0] - p1[0], p2[1] + p3[1] - p1[1]];
    target.setLineDash([5, 5]);
    target.strokeStyle = "rgba(255, 255, 255, 0.55)";
    target.beginPath();
    target.moveTo(...p2);
    target.lineTo(...p4);
    target.lineTo(...p3);
    target.stroke();
    target.setLineDash([]);
  }
  shown.forEach((s, i) => s && drawMarker(target, s, i, scale));
  void p5;
  target.restore();
}

function drawEdge(target, a, b, color, arrow) {
  target.strokeStyle = "rgba(0, 0, 0, 0.6)";
  target.lineWidth = 3.5;
  target.beginPath();
  target.moveTo(...a);
  target.lineTo(...b);
  target.stroke();
  target.strokeStyle = color;
  target.lineWidth = 1.5;
  target.stroke();
  if (!arrow) return;
  const angle = Math.atan2(b[1] - a[1], b[0] - a[0]);
  const mid = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2];
  target.fillStyle = color;
  target.beginPath();
  target.moveTo(mid[0] + 9 * Math.cos(angle), mid[1] + 9 * Math.sin(angle));
  target.lineTo(mid[0] + 7 * Math.cos(angle + 2.5), mid[1] + 7 * Math.sin(angle + 2.5));
  target.lineTo(mid[0] + 7 * Math.cos(angle - 2.5), mid[1] + 7 * Math.sin(angle - 2.5));
  target.closePath();
  target.fill();
}

function drawMarker(target, [x, y], index, scale) {
  const selected = index === state.selected;
  const color = POINTS[index].color;
  const r = selected ? 9 : 7;
  target.lineWidth = selected ? 2.5 : 1.5;
  target.strokeStyle = "rgba(0, 0, 0, 0.7)";
  target.beginPath();
  target.arc(x, y, r + 1, 0, 2 * Math.PI);
  target.stroke();
  target.strokeStyle = color;
  target.beginPath();
  target.arc(x, y, r, 0, 2 * Math.PI);
  target.stroke();
  // the exact spot: a fine cross with a gap, 1 px lines
  target.lineWidth = 1;
  target.beginPath();
  for (const [dx, dy] of [[1, 0], [-1, 0], [0, 1], [0, -1]]) {
    target.moveTo(x + dx * 2.5, y + dy * 2.5);
    target.lineTo(x + dx * (r + 5), y + dy * (r + 5));
  }
  target.stroke();
  if (scale >= 2) {
    target.fillStyle = color;
    target.fillRect(x - 0.75, y - 0.75, 1.5, 1.5);
  }
  target.font = "600 12px ui-monospace, Menlo, monospace";
  target.fillStyle = "rgba(0, 0, 0, 0.75)";
  target.fillText(POINTS[index].key, x + r + 5, y - r - 2);
  target.fillStyle = color;
  target.fillText(POINTS[index].key, x + r + 4, y - r - 3);
}

function isPlacing() {
  return state.image && state.cursor && !state.drag && state.armed !== null && !hitTest(state.cursor.x, state.cursor.y);
}

function drawCursor() {
  viewerEl.classList.toggle("placing", Boolean(isPlacing()));
  if (!isPlacing()) return;
  const { x, y } = state.cursor;
  const [cw, ch] = viewerSize();
  const gap = 7;
  ctx.save();
  for (const [width, style] of [[3, "rgba(0, 0, 0, 0.55)"], [1, POINTS[state.armed].color]]) {
    ctx.lineWidth = width;
    ctx.strokeStyle = style;
    ctx.beginPath();
    ctx.moveTo(0, y + 0.5); ctx.lineTo(x - gap, y + 0.5);
    ctx.moveTo(x + gap, y + 0.5); ctx.lineTo(cw, y + 0.5);
    ctx.moveTo(x + 0.5, 0); ctx.lineTo(x + 0.5, y - gap);
    ctx.moveTo(x + 0.5, y + gap); ctx.lineTo(x + 0.5, ch);
    ctx.stroke();
  }
  ctx.restore();
}

function drawLoupe() {
  const show = state.image && state.cursor && (isPlacing() || state.drag?.kind === "point");
  loupe.hidden = !show;
  if (!show) return;
  const size = 176;
  const dpr = window.devicePixelRatio || 1;
  if (loupe.width !== size * dpr) {
    loupe.width = size * dpr;
    loupe.height = size * dpr;
  }
  const { x, y } = state.cursor;
  const magnification = Math.min(160, Math.max(12, state.scale * 4));
  const [u, v] = toImage(x, y);
  const tx = size / 2 - (u + 0.5) * magnification;
  const ty = size / 2 - (v + 0.5) * magnification;
  loupeCtx.setTransform(dpr, 0, 0, dpr, 0, 0);
  loupeCtx.fillStyle = "#000";
  loupeCtx.fillRect(0, 0, size, size);
  const region = drawImageRegion(loupeCtx, magnification, tx, ty, size, size);
  if (region && magnification >= 14) drawPixelGrid(loupeCtx, region, magnification, tx, ty, size, size);
  drawPoints(loupeCtx, ([pu, pv]) => [tx + (pu + 0.5) * magnification, ty + (pv + 0.5) * magnification], magnification);
  loupeCtx.strokeStyle = "rgba(255, 255, 255, 0.9)";
  loupeCtx.lineWidth = 1;
  loupeCtx.beginPath();
  loupeCtx.moveTo(size / 2 + 0.5, size / 2 - 14); loupeCtx.lineTo(size / 2 + 0.5, size / 2 - 3);
  loupeCtx.moveTo(size / 2 + 0.5, size / 2 + 3); loupeCtx.lineTo(size / 2 + 0.5, size / 2 + 14);
  loupeCtx.moveTo(size / 2 - 14, size / 2 + 0.5); loupeCtx.lineTo(size / 2 - 3, size / 2 + 0.5);
  loupeCtx.moveTo(size / 2 + 3, size / 2 + 0.5); loupeCtx.lineTo(size / 2 + 14, size / 2 + 0.5);
  loupeCtx.stroke();
  const [cw] = viewerSize();
  const left = x + 28 + size > cw ? x - 28 - size : x + 28;
  const top = y - 28 - size >= 8 ? y - 28 - size : y + 28; // above the cursor, or below near the top
  loupe.style.left = `${left}px`;
  loupe.style.top = `${top}px`;
}

function updateHud() {
  $("hud-view").textContent = VIEW_NAMES[state.view];
  $("hud-zoom").textContent = state.image ? `×${state.scale >= 10 ? state.scale.toFixed(1) : state.scale.toFixed(2)}` : "—";
  if (state.image && state.cursor) {
    const [u, v] = toImage(state.cursor.x, state.cursor.y);
    $("hud-cursor").textContent = `${u.toFixed(2)}, ${v.toFixed(2)} px`;
  } else {
    $("hud-cursor").textContent = "—";
  }
}

// ------------------------------------------------------------------------------ points and history
function snapshot() {
  return { view: state.view, points: state.points.map((p) => ({ raw: p.raw && [...p.raw], view: p.view && [...p.view] })) };
}

function pushHistory() {
  state.history.push(snapshot());
  if (state.history.length > 200) state.history.shift();
  state.future = [];
  updatePanel();
}

function restore(shot) {
  state.points = shot.points.map((p) => ({ raw: p.raw, view: shot.view === state.view ? p.view : null, seq: 0 }));
  if (shot.view !== state.view) refreshViewCoords();
  state.points.forEach((p, i) => { if (p.view && !p.raw) convertToRaw(i); });
  state.armed = firstUnplaced();
  afterPointsChanged();
}

function undo() {
  if (!state.history.length) return;
  state.future.push(snapshot());
  restore(state.history.pop());
}

function redo() {
  if (!state.future.length) return;
  state.history.push(snapshot());
  restore(state.future.pop());
}

function firstUnplaced() {
  const index = state.points.findIndex((p) => !p.view && !p.raw);
  return index === -1 ? null : index;
}

function setPoint(index, viewCoords) {
  const point = state.points[index];
  point.view = viewCoords;
  point.raw = state.view === "raw" ? [...viewCoords] : null;
  point.seq += 1;
  if (state.view !== "raw") convertToRaw(index);
}

function convertToRaw(index) {
  const point = state.points[index];
  const seq = point.seq;
  const view = state.view;
  const job = call("POST", `/api/runs/${state.runId}/views/${view}/to-raw`, { points: [point.view] }).then((res) => {
    if (point.seq !== seq) return;
    if (!res.ok) {
      showMessage("error", reason(res.data, "Could not convert the click to raw pixels."));
      handleAuth(res.status);
      return;
    }
    const raw = res.data.points[0];
    if (raw === null) {
      showMessage("error", `${POINTS[index].key} is outside what the camera sees; place it again.`);
      point.view = null;
      point.raw = null;
      state.armed = index;
    } else {
      point.raw = raw;
    }
    afterPointsChanged();
  });
  state.pending.add(job);
  job.finally(() => state.pending.delete(job));
}

async function refreshViewCoords() {
  const placed = state.points.map((p, i) => [p, i]).filter(([p]) => p.raw);
  if (!placed.length) return;
  if (state.view === "raw") {
    placed.forEach(([p]) => { p.view = [...p.raw]; });
    afterPointsChanged();
    return;
  }
  const view = state.view;
  const seqs = placed.map(([p]) => p.seq);
  const res = await call("POST", `/api/runs/${state.runId}/views/${view}/from-raw`, { points: placed.map(([p]) => p.raw) });
  if (!res.ok || view !== state.view) return;
  placed.forEach(([p], k) => { if (p.seq === seqs[k]) p.view = res.data.points[k]; });
  afterPointsChanged();
}

function afterPointsChanged() {
  updatePanel();
  draw();
}

function hitTest(x, y) {
  let best = null;
  state.points.forEach((p, i) => {
    if (!p.view) return;
    const [sx, sy] = toScreen(p.view);
    const d = Math.hypot(sx - x, sy - y);
    if (d <= HIT_RADIUS && (best === null || d < best.d)) best = { i, d };
  });
  return best ? best.i : null;
}

function nudge(dx, dy, big) {
  const point = state.points[state.selected];
  if (!point || !point.view) return;
  const now = performance.now();
  if (!(state.lastNudge.index === state.selected && now - state.lastNudge.at < 800)) pushHistory();
  state.lastNudge = { at: now, index: state.selected };
  const step = (state.scale >= HIGH_ZOOM ? 0.1 : 1) * (big ? 10 : 1);
  setPoint(state.selected, [point.view[0] + dx * step, point.view[1] + dy * step]);
  afterPointsChanged();
}

// ------------------------------------------------------------------------------------- the panel
function updatePanel() {
  const list = $("points");
  list.replaceChildren(
    ...POINTS.map((meta, i) => {
      const point = state.points[i];
      const li = document.createElement("li");
      li.className = i === state.selected ? "selected" : "";
      li.dataset.index = String(i);
      li.title = `${meta.hint} — press ${i + 1} to (re)place`;
      const coord = point.raw
        ? `${point.raw[0].toFixed(2)}, ${point.raw[1].toFixed(2)}`
        : point.view ? "converting…" : "not placed";
      li.innerHTML = `<kbd>${i + 1}</kbd><span class="name" style="color:${meta.color}">${meta.key}</span>` +
        `<span class="coord ${point.raw ? "" : "empty"}">${coord}</span><span class="swatch" style="background:${meta.color}"></span>` +
        (i === state.armed ? `<span class="hint">${meta.hint}</span>` : "");
      li.addEventListener("click", () => select(i, true));
      return li;
    }),
  );
  $("undo-btn").disabled = !state.history.length;
  $("redo-btn").disabled = !state.future.length;
  $("submit-btn").disabled = !state.frame || state.submitting || !state.points.every((p) => p.view || p.raw);
  updatePrompt();
}

function updatePrompt() {
  const prompt = $("prompt");
  prompt.classList.remove("done");
  if (!state.runId) { prompt.textContent = "Pick a run to start labelling"; return; }
  if (!state.frame) { prompt.textContent = state.doneText || "Loading…"; return; }
  if (state.armed !== null) {
    const point = state.points[state.armed];
    const text = point.view || point.raw
      ? `${POINTS[state.armed].key} selected: click to move it (${POINTS[state.armed].hint}), or nudge with the arrow keys`
      : POINTS[state.armed].prompt;
    prompt.innerHTML = `<span class="dot" style="background:${POINTS[state.armed].color}"></span>${text}`;
    return;
  }
  prompt.classList.add("done");
  prompt.textContent = state.editing
    ? `Editing your label (version ${state.editing.version}) — adjust, then Enter replaces it`
    : "All four points placed — drag or nudge to refine, Enter to submit";
}

function select(index, arm) {
  state.selected = index;
  if (arm) state.armed = index;
  afterPointsChanged();
}

function showMessage(kind, text, action = null) {
  const box = $("message");
  if (!text) { box.hidden = true; return; }
  box.className = `message ${kind}`;
  box.textContent = text;
  if (action) {
    const button = document.createElement("button");
    button.className = "btn small";
    button.textContent = action.label;
    button.addEventListener("click", action.run);
    box.append(document.createElement("br"), button);
  }
  box.hidden = false;
}

function handleAuth(status) {
  if (status === 401 || status === 403) {
    $("token-field").hidden = false;
    $("token").focus();
  }
}

function setProgress(counts) {
  if (!counts) return;
  $("progress").hidden = false;
  const done = counts.labeled_by_annotator;
  $("progress-fill").style.width = `${counts.kept ? (100 * done) / counts.kept : 0}%`;
  $("progress-text").textContent = `you: ${done} of ${counts.kept} kept frames · all annotators: ${counts.labeled} · skipped ${counts.skipped}`;
}

function showResult(data) {
  state.lastResult = data;
  state.revealed = false;
  $("result-card").hidden = false;
  $("reveal").hidden = true;
  $("result-frame").textContent = `· frame ${data.label.frame} v${data.label.version}`;
  const pose = data.pose;
  const u = data.uncertainty;
  const rows = [
    ["x", `${(pose.x_m * 1000).toFixed(2)} mm`],
    ["y", `${(pose.y_m * 1000).toFixed(2)} mm`],
    ["θ", `${pose.theta_deg.toFixed(3)}°`],
    ["square", `${pose.square[0]}, ${pose.square[1]}`],
    ["shape residual", `${pose.residual_mm.toFixed(2)} mm`],
    ["±1 px clicks", `${u.x_mm.toFixed(2)} / ${u.y_mm.toFixed(2)} mm, ${u.theta_deg.toFixed(2)}°`],
  ];
  if (pose.p2_along === "y") rows.push(["note", "P2 followed a y-line"]);
  $("result-pose").innerHTML = rows.map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`).join("");
}

function reveal() {
  const data = state.lastResult;
  if (!data) return;
  state.revealed = true;
  $("reveal").hidden = false;
  const d = data.difference;
  $("result-diff").innerHTML = d
    ? [["Δx", `${d.dx_mm.toFixed(2)} mm`], ["Δy", `${d.dy_mm.toFixed(2)} mm`], ["distance", `${d.distance_mm.toFixed(2)} mm`], ["Δθ", `${d.dtheta_deg.toFixed(3)}°`]]
      .map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`).join("")
    : `<dt>estimate</dt><dd>none for this frame</dd>`;
}

// ------------------------------------------------------------------------------- frames and runs
function resetPoints() {
  state.points = POINTS.map(() => ({ raw: null, view: null, seq: 0 }));
  state.history = [];
  state.future = [];
  state.selected = 0;
  state.armed = 0;
  state.editing = null;
}

async function loadImage(url) {
  const img = new Image();
  img.decoding = "async";
  img.src = url;
  await img.decode();
  return img;
}

function setViewButtons() {
  const views = (state.frame && state.frame.views) || { raw: true };
  for (const button of $("view-buttons").querySelectorAll("button")) {
    const view = button.dataset.view;
    button.disabled = !(view in views);
    button.classList.toggle("on", view === state.view);
    button.setAttribute("aria-checked", String(view === state.view));
  }
}

async function showFrame(info, startedAt) {
  const token = ++state.loadToken;
  state.frame = info;
  resetPoints();
  if (!(state.view in (info.views || {}))) state.view = "raw";
  $("frame-number").textContent = String(info.frame);
  $("frame-time").textContent = `t = ${info.t.toFixed(2)} s`;
  setViewButtons();
  setProgress(info.counts);
  const mine = (info.labels || []).find((l) => l.annotator === state.annotator);
  if (mine) {
    state.editing = { id: mine.id, version: mine.version };
    state.points = [mine.crosshair_px, ...mine.corners_px].map((raw) => ({ raw, view: null, seq: 0 }));
    state.armed = null;
    state.selected = 0;
  }
  updatePanel();
  await loadView(token, true);
  if (token !== state.loadToken) return;
  state.shownFrame = info.frame;
  if (startedAt !== undefined) window.labelerStats.nextFrameMs.push(performance.now() - startedAt);
  history.replaceState(null, "", `/label?run=${state.runId}&frame=${info.frame}`);
  viewerEl.focus({ preventScroll: true });
}

async function loadView(token = state.loadToken, refit = false) {
  if (!state.frame) return;
  const viewToken = ++state.viewToken; // a quick V V must not show the view asked for first
  $("viewer-busy").hidden = false;
  try {
    const img = await loadImage(`${state.frame.image_url}?view=${state.view}`);
    if (token !== state.loadToken || viewToken !== state.viewToken) return;
    state.image = img;
    state.imageSize = [img.naturalWidth, img.naturalHeight];
    state.shownView = state.view;
    $("viewer-empty").hidden = true;
    state.points.forEach((p) => { p.view = null; });
    await refreshViewCoords();
    if (viewToken !== state.viewToken) return;
    const placed = state.points.filter((p) => p.view).map((p) => p.view);
    if (refit || placed.length) fit(placed.length ? placed : null);
    afterPointsChanged();
  } catch {
    showMessage("error", `Could not load frame ${state.frame.frame} (${state.view} view).`);
  } finally {
    if (viewToken === state.viewToken) $("viewer-busy").hidden = true;
  }
}

function noFrame(text) {
  state.frame = null;
  state.shownFrame = null;
  state.image = null;
  state.doneText = text;
  $("viewer-empty").hidden = false;
  $("viewer-empty").querySelector("p").textContent = text;
  $("frame-number").textContent = "—";
  $("frame-time").textContent = "";
  resetPoints();
  afterPointsChanged();
}

async function nextFrame({ skipCurrent = false } = {}) {
  if (!state.runId) return;
  if (!state.annotator) {
    showMessage("warn", "Enter your name first: labels are kept per annotator.");
    $("annotator").focus();
    return;
  }
  const startedAt = performance.now();
  if (skipCurrent && state.frame) state.skip.add(state.frame.frame);
  const params = new URLSearchParams({ annotator: state.annotator, skip: [...state.skip].join(",") });
  const res = await call("GET", `/api/runs/${state.runId}/labeling/next?${params}`);
  if (!res.ok) {
    showMessage("error", reason(res.data, "Could not get the next frame."));
    return;
  }
  setProgress(res.data.counts);
  if (res.data.frame === null) {
    const c = res.data.counts;
    noFrame(c.kept ? `Nothing left to label in this run: you labelled ${c.labeled_by_annotator} of ${c.kept} kept frames, skipped ${c.skipped}.` : "This run has no kept frames yet.");
    return;
  }
  showMessage(null);
  await showFrame(res.data, startedAt);
}

async function openFrame(frame) {
  const startedAt = performance.now();
  const res = await call("GET", `/api/runs/${state.runId}/labeling/frames/${frame}`);
  if (!res.ok) {
    showMessage("error", reason(res.data, `Frame ${frame} cannot be labelled.`));
    return nextFrame();
  }
  await showFrame(res.data, startedAt);
}

async function loadRuns(preferred) {
  const res = await call("GET", "/api/runs?limit=200");
  const select = $("run-select");
  const runs = (res.ok && res.data && res.data.data) || [];
  if (!runs.length) {
    select.innerHTML = `<option value="">no runs yet</option>`;
    return null;
  }
  select.innerHTML = runs
    .map((r) => `<option value="${r.id}">#${r.id} ${escapeHtml(r.name || r.source)} · ${r.status} · ${r.kept_frames ?? 0} kept</option>`)
    .join("");
  const chosen = runs.find((r) => String(r.id) === String(preferred)) || runs.find((r) => (r.kept_frames ?? 0) > 0) || runs[0];
  select.value = String(chosen.id);
  return chosen.id;
}

function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

function selectRun(runId) {
  state.runId = runId;
  state.skip = new Set();
  $("nav-score").href = `/score?run=${runId}`;
}

// ---------------------------------------------------------------------------------------- submit
function parseSquare() {
  const text = $("square-input").value.trim();
  if (!text) return null;
  const parts = text.split(/[\s,;]+/).map(Number);
  return parts.length === 2 && parts.every(Number.isInteger) ? parts : "invalid";
}

async function submit({ replaceVersion } = {}) {
  if (!state.frame || state.submitting || (replaceVersion === undefined && $("submit-btn").disabled)) return;
  state.submitting = true;
  try {
    await submitNow(replaceVersion);
  } finally {
    state.submitting = false;
    updatePanel();
  }
}

async function submitNow(replaceVersion) {
  if (!state.annotator) {
    showMessage("warn", "Enter your name first: labels are kept per annotator.");
    $("annotator").focus();
    return;
  }
  const square = parseSquare();
  if (square === "invalid") {
    showMessage("error", "Square: give two integers, e.g. 7, 12");
    return;
  }
  const startedAt = performance.now();
  await Promise.all([...state.pending]);
  if (!state.points.every((p) => p.raw)) {
    showMessage("error", "Every point must be placed on the camera image.");
    return;
  }
  const body = {
    crosshair_px: state.points[0].raw,
    corners_px: state.points.slice(1).map((p) => p.raw),
    annotator: state.annotator,
    view: state.view,
    zoom: Math.round(state.scale * 1000) / 1000,
  };
  if (square) body.square = square;
  const expected = replaceVersion ?? (state.editing ? state.editing.version : undefined);
  if (expected !== undefined) body.expected_version = expected;
  $("submit-btn").disabled = true;
  const res = await call("POST", `/api/runs/${state.runId}/frames/${state.frame.frame}/labels`, body);
  window.labelerStats.submitMs.push(performance.now() - startedAt);
  if (res.status === 201) {
    showResult(res.data);
    showMessage("ok", `Saved frame ${res.data.label.frame} (version ${res.data.label.version}).`);
    await nextFrame();
    return;
  }
  updatePanel();
  if (res.status === 409) {
    const current = res.data && res.data.current;
    showMessage("warn", reason(res.data, "This label changed elsewhere."), current
      ? { label: `Replace version ${current.version} with these clicks`, run: () => submit({ replaceVersion: current.version }) }
      : null);
    return;
  }
  handleAuth(res.status);
  showMessage("error", reason(res.data, `Submit failed (${res.status}).`));
}

// ---------------------------------------------------------------------------------------- input
async function setView(view) {
  if (!state.frame || !(view in (state.frame.views || {})) || view === state.view) return;
  state.view = view;
  setViewButtons();
  await Promise.all([...state.pending]); // clicks made in the old view reach raw pixels first
  if (view === state.view) loadView(state.loadToken, true);
}

function cycleView() {
  if (!state.frame) return;
  const available = VIEWS.filter((v) => v in (state.frame.views || {}));
  setView(available[(available.indexOf(state.view) + 1) % available.length]);
}

function pointerPos(event) {
  const rect = canvas.getBoundingClientRect();
  return { x: event.clientX - rect.left, y: event.clientY - rect.top };
}

canvas.addEventListener("pointerdown", (event) => {
  if (!state.image) return;
  viewerEl.focus({ preventScroll: true });
  const pos = pointerPos(event);
  canvas.setPointerCapture(event.pointerId);
  const hit = event.button === 0 ? hitTest(pos.x, pos.y) : null;
  if (hit !== null) {
    state.selected = hit;
    state.drag = { kind: "point", index: hit, start: pos, before: snapshot(), moved: false };
  } else {
    state.drag = { kind: event.button === 0 ? "click" : "pan", start: pos, last: pos, moved: false };
  }
  draw();
});

canvas.addEventListener("pointermove", (event) => {
  const pos = pointerPos(event);
  state.cursor = pos;
  const drag = state.drag;
  if (drag && drag.kind === "point") {
    if (!drag.moved) {
      if (Math.hypot(pos.x - drag.start.x, pos.y - drag.start.y) < 2) return;
      drag.moved = true;
      state.history.push(drag.before); // one undo step per drag
      state.future = [];
    }
    state.points[drag.index].view = toImage(pos.x, pos.y);
    state.points[drag.index].raw = null;
    state.points[drag.index].seq += 1;
  } else if (drag && (drag.kind === "click" || drag.kind === "pan")) {
    if (Math.hypot(pos.x - drag.start.x, pos.y - drag.start.y) > 4) drag.moved = true;
    if (drag.moved || drag.kind === "pan") {
      state.tx += pos.x - drag.last.x;
      state.ty += pos.y - drag.last.y;
      viewerEl.classList.add("panning");
    }
    drag.last = pos;
  }
  viewerEl.classList.toggle("over-point", !drag && hitTest(pos.x, pos.y) !== null);
  draw();
});

canvas.addEventListener("pointerup", (event) => {
  const drag = state.drag;
  state.drag = null;
  viewerEl.classList.remove("panning");
  if (!drag) return;
  const pos = pointerPos(event);
  if (drag.kind === "point") {
    if (drag.moved) setPoint(drag.index, toImage(pos.x, pos.y));
  } else if (drag.kind === "click" && !drag.moved && state.armed !== null) {
    pushHistory();
    const index = state.armed;
    setPoint(index, toImage(pos.x, pos.y));
    state.selected = index;
    state.armed = firstUnplaced();
  }
  afterPointsChanged();
});

canvas.addEventListener("pointerleave", () => {
  state.cursor = null;
  draw();
});

canvas.addEventListener("wheel", (event) => {
  if (!state.image) return;
  event.preventDefault();
  const pos = pointerPos(event);
  const delta = event.deltaMode === 1 ? event.deltaY * 33 : event.deltaY;
  zoomAt(pos.x, pos.y, Math.exp(-delta * 0.0015));
}, { passive: false });

canvas.addEventListener("contextmenu", (event) => event.preventDefault());

document.addEventListener("keydown", (event) => {
  const tag = (event.target && event.target.tagName) || "";
  if (["INPUT", "SELECT", "TEXTAREA"].includes(tag)) {
    if (event.key === "Escape") event.target.blur();
    return;
  }
  if ((tag === "BUTTON" || tag === "SUMMARY") && (event.key === "Enter" || event.key === " ")) return; // the control's own action
  const ctrl = event.ctrlKey || event.metaKey;
  const key = event.key;
  let handled = true;
  if (ctrl && (key === "z" || key === "Z")) {
    if (event.shiftKey) redo(); else undo();
  } else if (ctrl && (key === "y" || key === "Y")) {
    redo();
  } else if (ctrl) {
    handled = false;
  } else if (["1", "2", "3", "4"].includes(key)) {
    select(Number(key) - 1, true);
  } else if (key.startsWith("Arrow")) {
    const [dx, dy] = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[key];
    nudge(dx, dy, event.shiftKey);
  } else if (key === "Enter") {
    submit();
  } else if (key === "n" || key === "N") {
    nextFrame();
  } else if (key === "s" || key === "S") {
    nextFrame({ skipCurrent: true });
  } else if (key === "r" || key === "R") {
    reveal();
  } else if (key === "v" || key === "V") {
    cycleView();
  } else if (key === "f" || key === "F") {
    fit();
  } else if (key === "+" || key === "=") {
    const [cw, ch] = viewerSize();
    zoomAt(cw / 2, ch / 2, 1.5);
  } else if (key === "-") {
    const [cw, ch] = viewerSize();
    zoomAt(cw / 2, ch / 2, 1 / 1.5);
  } else if (key === "Escape") {
    state.armed = null;
    afterPointsChanged();
  } else if (key === "Delete" || key === "Backspace") {
    if (state.points[state.selected].view || state.points[state.selected].raw) {
      pushHistory();
      state.points[state.selected] = { raw: null, view: null, seq: state.points[state.selected].seq + 1 };
      state.armed = state.selected;
      afterPointsChanged();
    }
  } else {
    handled = false;
  }
  if (handled) event.preventDefault();
});

// ---------------------------------------------------------------------------------------- wiring
$("view-buttons").addEventListener("click", (event) => {
  const button = event.target.closest("button[data-view]");
  if (button) setView(button.dataset.view);
});
$("undo-btn").addEventListener("click", undo);
$("redo-btn").addEventListener("click", redo);
$("clear-btn").addEventListener("click", () => {
  pushHistory();
  const editing = state.editing;
  resetPoints();
  state.editing = editing;
  afterPointsChanged();
});
$("submit-btn").addEventListener("click", () => submit());
$("skip-btn").addEventListener("click", () => nextFrame({ skipCurrent: true }));
$("next-btn").addEventListener("click", () => nextFrame());
$("reveal-btn").addEventListener("click", reveal);
$("annotator").addEventListener("change", (event) => {
  state.annotator = event.target.value.trim();
  try { localStorage.setItem(NAME_KEY, state.annotator); } catch { /* private mode */ }
  if (state.annotator && state.runId && !state.frame) nextFrame();
});
$("token").addEventListener("change", (event) => {
  try { localStorage.setItem(TOKEN_KEY, event.target.value.trim()); } catch { /* private mode */ }
  showMessage("ok", "Token saved in this browser.");
});
$("run-select").addEventListener("change", (event) => {
  selectRun(event.target.value);
  history.replaceState(null, "", `/label?run=${state.runId}`);
  nextFrame();
});
new ResizeObserver(() => { resizeCanvas(); draw(); }).observe(viewerEl);

async function main() {
  resizeCanvas();
  const params = new URLSearchParams(location.search);
  try { state.annotator = localStorage.getItem(NAME_KEY) || ""; } catch { state.annotator = ""; }
  $("annotator").value = state.annotator;
  const runId = await loadRuns(params.get("run"));
  updatePanel();
  if (runId === null) {
    noFrame("No runs yet: start one on the dashboard.");
    return;
  }
  selectRun(runId);
  if (!state.annotator) {
    noFrame("Enter your name to start.");
    $("annotator").focus();
    return;
  }
  const frame = params.get("frame");
  if (frame !== null && String(runId) === params.get("run")) await openFrame(Number(frame));
  else await nextFrame();
}

main();
