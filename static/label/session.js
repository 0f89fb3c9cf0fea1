// The labelling session against the API: runs, annotator, next / previous frame (the browser history
// holds the frames shown, so Back stays in the labeler), views, submit, "cannot be labelled" marks
// and reveal.  Blind mode: the estimate is never shown before submitting.

import { request as call, detailText as reason } from "../js/api.js";
import { afterPointsChanged, handleAuth, previousFrame, setProgress, showMessage, showRefusal, updatePanel } from "./panel.js";
import { isPlaced, pointsFromLabel, refreshViewCoords, resetPoints, usesRefined } from "./points.js";
import { $, UNLABELABLE, VIEWS, state } from "./state.js";
import { fit, overview, viewerEl } from "./viewer.js";

function row(key, value) {
  return `<dt>${key}</dt><dd>${value}</dd>`;
}

export function showResult(data) {
  state.lastResult = data;
  state.revealed = false;
  $("result-card").hidden = false;
  $("reveal").hidden = true;
  $("result-frame").textContent = `· frame ${data.label.frame} v${data.label.version}`;
  const pose = data.pose;
  const u = data.uncertainty;
  const e = data.expected;
  const refined = (data.points || []).filter((p) => p.used === "refined").map((p) => p.point);
  const rows = [
    ["x", `${(pose.x_m * 1000).toFixed(2)} mm`],
    ["y", `${(pose.y_m * 1000).toFixed(2)} mm`],
    ["θ", `${pose.theta_deg.toFixed(3)}°`],
    ["square", `${pose.square[0]}, ${pose.square[1]}`],
    ["shape residual", `${pose.residual_mm.toFixed(2)} mm`],
    ["expected error", e ? `${e.x_mm.toFixed(3)} / ${e.y_mm.toFixed(3)} mm, ${e.theta_deg.toFixed(3)}°` : "—"],
    ["±1 px clicks", `${u.x_mm.toFixed(2)} / ${u.y_mm.toFixed(2)} mm, ${u.theta_deg.toFixed(2)}°`],
    ["refined", refined.length ? refined.join(" ") : "none (raw clicks)"],
  ];
  if (pose.p2_along === "y") rows.push(["note", "P2 followed a y-line"]);
  $("result-pose").innerHTML = rows.map(([k, v]) => row(k, v)).join("");
}

export function reveal() {
  const data = state.lastResult;
  if (!data) return;
  state.revealed = true;
  $("reveal").hidden = false;
  const d = data.difference;
  $("result-diff").innerHTML = d
    ? [["Δx", `${d.dx_mm.toFixed(2)} mm`], ["Δy", `${d.dy_mm.toFixed(2)} mm`], ["distance", `${d.distance_mm.toFixed(2)} mm`], ["Δθ", `${d.dtheta_deg.toFixed(3)}°`]]
      .map(([k, v]) => row(k, v)).join("")
    : `<dt>estimate</dt><dd>none for this frame</dd>`;
}

export async function loadImage(url) {
  const img = new Image();
  img.decoding = "async";
  img.src = url;
  await img.decode();
  return img;
}

export function setViewButtons() {
  const views = (state.frame && state.frame.views) || { raw: true };
  for (const button of $("view-buttons").querySelectorAll("button")) {
    const view = button.dataset.view;
    button.disabled = !(view in views);
    button.classList.toggle("on", view === state.view);
    button.setAttribute("aria-checked", String(view === state.view));
  }
}

function frameUrl(frame) {
  return `/label?run=${state.runId}&frame=${frame}`;
}

/** Put ``info`` on screen.  ``how``: "new" (pushed onto the browser history), "history" (Back /
 * Forward / P: the history entry at ``index``), "first" (replaces the labeler's entry). */
export async function showFrame(info, startedAt, { how = "new", index = null } = {}) {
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
    state.points = pointsFromLabel(mine);
    state.armed = null;
    state.selected = 0;
  }
  const marks = info.unlabelable || [];
  $("marked-note").hidden = !marks.length;
  if (marks.length) {
    $("marked-note").textContent = `Marked as not labelable (${marks.map((m) => `${m.reason.replace("_", " ")} by ${m.annotator}`).join("; ")}).`;
  }
  if (how === "history") {
    state.visitIndex = index;
  } else {
    state.visited = state.visited.slice(0, state.visitIndex + 1);
    state.visited.push(info.frame);
    state.visitIndex = state.visited.length - 1;
    const entry = { frame: info.frame, index: state.visitIndex, run: state.runId };
    if (how === "first") history.replaceState(entry, "", frameUrl(info.frame));
    else history.pushState(entry, "", frameUrl(info.frame));
  }
  updatePanel();
  await loadView(token, true);
  if (token !== state.loadToken) return;
  state.shownFrame = info.frame;
  state.inputs = { clicks: 0, keys: 0, wheel: 0, drags: 0 };
  updatePanel();
  if (startedAt !== undefined) window.labelerStats.nextFrameMs.push(performance.now() - startedAt);
  viewerEl.focus({ preventScroll: true });
}

export async function loadView(token = state.loadToken, refit = false) {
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
    state.points.forEach((p) => { p.view = null; if (p.refined) p.refined.view = null; });
    await refreshViewCoords();
    if (viewToken !== state.viewToken) return;
    const placed = state.points.filter((p) => p.view).map((p) => p.view);
    if (placed.length) fit(placed);
    else if (refit) overview(); // opens on the crosshair's neighbourhood: all four points in view
    afterPointsChanged();
  } catch {
    showMessage("error", `Could not load frame ${state.frame.frame} (${state.view} view).`);
  } finally {
    if (viewToken === state.viewToken) $("viewer-busy").hidden = true;
  }
}

export function noFrame(text) {
  state.frame = null;
  state.shownFrame = null;
  state.image = null;
  state.doneText = text;
  $("viewer-empty").hidden = false;
  $("viewer-empty").querySelector("p").textContent = text;
  $("frame-number").textContent = "—";
  $("frame-time").textContent = "";
  $("marked-note").hidden = true;
  resetPoints();
  afterPointsChanged();
}

function needName() {
  if (state.annotator) return false;
  showMessage("warn", "Enter your name first: labels are kept per annotator.");
  $("annotator").focus();
  return true;
}

export async function nextFrame({ skipCurrent = false, first = false } = {}) {
  if (!state.runId || needName()) return;
  const startedAt = performance.now();
  if (skipCurrent && state.frame) state.skip.add(state.frame.frame);
  // N asks for another frame than the one on screen (it may come back later; S skips it for good)
  const passing = state.frame && !skipCurrent ? [state.frame.frame] : [];
  const params = new URLSearchParams({ annotator: state.annotator, skip: [...state.skip, ...passing].join(",") });
  const res = await call("GET", `/api/runs/${state.runId}/labeling/next?${params}`);
  if (!res.ok) {
    showMessage("error", reason(res.data, "Could not get the next frame."));
    return;
  }
  setProgress(res.data.counts);
  if (res.data.frame === null && passing.length) {
    showMessage("warn", "No other frame to offer: this one is the last left for you.");
    return;
  }
  if (res.data.frame === null) {
    const c = res.data.counts;
    const marked = c.unlabelable ? `, ${c.unlabelable} marked not labelable` : "";
    noFrame(c.kept ? `Nothing left to label in this run: you labelled ${c.labeled_by_annotator} of ${c.kept} kept frames, skipped ${c.skipped}${marked}.` : "This run has no kept frames yet.");
    return;
  }
  showMessage(null);
  await showFrame(res.data, startedAt, { how: first ? "first" : "new" });
}

export async function openFrame(frame, { how = "new", index = null } = {}) {
  const startedAt = performance.now();
  const res = await call("GET", `/api/runs/${state.runId}/labeling/frames/${frame}`);
  if (!res.ok) {
    showMessage("error", reason(res.data, `Frame ${frame} cannot be labelled.`));
    return nextFrame({ first: how === "first" });
  }
  await showFrame(res.data, startedAt, { how, index });
}

/** P / Prev: the frame shown before this one (through the browser history, so Back does the same). */
export function previous() {
  if (previousFrame() !== null) history.back();
}

export async function loadRuns(preferred) {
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

export function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

export function selectRun(runId) {
  state.runId = runId;
  state.skip = new Set();
  state.visited = [];
  state.visitIndex = -1;
  $("nav-score").href = `/score?run=${runId}`;
}

// ---------------------------------------------------------------------------------------- submit
function parseSquare() {
  const text = $("square-input").value.trim();
  if (!text) return null;
  const parts = text.split(/[\s,;]+/).map(Number);
  return parts.length === 2 && parts.every(Number.isInteger) ? parts : "invalid";
}

export async function submit({ replaceVersion } = {}) {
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
  if (needName()) return;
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
    // per point: the refined position unless the person kept the click (or nothing was refinable)
    points: state.points.map((p) => ({ use: usesRefined(p) ? "refined" : "click", zoom: p.zoom, view: p.placedView || state.view })),
  };
  if (square) body.square = square;
  const expected = replaceVersion ?? (state.editing ? state.editing.version : undefined);
  if (expected !== undefined) body.expected_version = expected;
  $("submit-btn").disabled = true;
  const res = await call("POST", `/api/runs/${state.runId}/frames/${state.frame.frame}/labels`, body);
  window.labelerStats.submitMs.push(performance.now() - startedAt);
  if (res.status === 201) {
    window.labelerStats.inputsPerFrame.push({ frame: state.frame.frame, ...state.inputs });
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
  if (res.status === 422 && res.data && res.data.field) showRefusal(reason(res.data, "Refused."), res.data.field);
  else showMessage("error", reason(res.data, `Submit failed (${res.status}).`));
}

// ---------------------------------------------------------------------------------------- cannot be labelled
export function toggleMarkMenu(open = null) {
  const menu = $("mark-menu");
  menu.hidden = open === null ? !menu.hidden : !open;
  if (!menu.hidden) $("mark-note").value = "";
}

export async function markUnlabelable(which) {
  if (!state.frame || needName()) return;
  const choice = UNLABELABLE[which];
  const body = { reason: choice.reason, annotator: state.annotator, note: $("mark-note").value.trim() };
  const frame = state.frame.frame;
  const res = await call("POST", `/api/runs/${state.runId}/frames/${frame}/unlabelable`, body);
  toggleMarkMenu(false);
  if (!res.ok) {
    handleAuth(res.status);
    showMessage("error", reason(res.data, `Could not mark frame ${frame}.`));
    return;
  }
  showMessage("ok", `Frame ${frame} marked as not labelable (${choice.text}); nobody is offered it again.`);
  const saved = $("message").textContent;
  await nextFrame();
  if ($("message").hidden) showMessage("ok", saved);
}

export async function setView(view) {
  if (!state.frame || !(view in (state.frame.views || {})) || view === state.view) return;
  state.view = view;
  setViewButtons();
  await Promise.all([...state.pending]); // clicks made in the old view reach raw pixels first
  if (view === state.view) loadView(state.loadToken, !state.points.some(isPlaced));
}

export function cycleView() {
  if (!state.frame) return;
  const available = VIEWS.filter((v) => v in (state.frame.views || {}));
  setView(available[(available.indexOf(state.view) + 1) % available.length]);
}
