// The four points (P5, P1, P2, P3): placing, refining, nudging, undo/redo history, and raw <-> view conversion.
//
// Clicks are kept in the shown view's pixels for drawing and in RAW-frame pixels (converted by the
// server, exact) for storage, whatever view was shown.  Every click is refined by the server
// (POST .../refine); the point then uses the refined position unless the person keeps the click (K).

import { request as call, detailText as reason } from "../js/api.js";
import { afterPointsChanged, clearRefusalFor, handleAuth, showMessage, updatePanel } from "./panel.js";
import { HIGH_ZOOM, POINTS, newPoint, state } from "./state.js";

export function isPlaced(point) {
  return Boolean(point.view || point.raw);
}

export function usesRefined(point) {
  return point.use === "refined" && Boolean(point.refined);
}

/** The position the label takes, in raw pixels (null while converting). */
export function usedRaw(point) {
  return usesRefined(point) ? point.refined.raw : point.raw;
}

/** The position the label takes, in the shown view's pixels. */
export function usedView(point) {
  return usesRefined(point) && point.refined.view ? point.refined.view : point.view;
}

function copyPoint(p) {
  return {
    raw: p.raw && [...p.raw], view: p.view && [...p.view], use: p.use, zoom: p.zoom, placedView: p.placedView,
    refined: p.refined && { ...p.refined, raw: [...p.refined.raw], view: p.refined.view && [...p.refined.view] },
    refineError: p.refineError,
  };
}

export function snapshot() {
  return { view: state.view, points: state.points.map(copyPoint) };
}

export function pushHistory() {
  state.history.push(snapshot());
  if (state.history.length > 200) state.history.shift();
  state.future = [];
  updatePanel();
}

function restore(shot) {
  state.points = shot.points.map((p) => {
    const point = { ...newPoint(), ...copyPoint(p) };
    if (shot.view !== state.view) {
      point.view = null;
      if (point.refined) point.refined.view = null;
    }
    return point;
  });
  if (shot.view !== state.view) refreshViewCoords();
  state.points.forEach((p, i) => { if (p.view && !p.raw) convertToRaw(i); });
  state.armed = firstUnplaced();
  afterPointsChanged();
}

export function undo() {
  if (!state.history.length) return;
  state.future.push(snapshot());
  restore(state.history.pop());
}

export function redo() {
  if (!state.future.length) return;
  state.history.push(snapshot());
  restore(state.future.pop());
}

export function firstUnplaced() {
  const index = state.points.findIndex((p) => !isPlaced(p));
  return index === -1 ? null : index;
}

function track(job) {
  state.pending.add(job);
  job.finally(() => state.pending.delete(job));
  return job;
}

/** Place (or move) a point at view pixels.  A click or drag is refined (``manual`` false); a nudge
 * sets the exact position the person wants (``manual`` true: the point keeps its click). */
export function setPoint(index, viewCoords, { manual = false } = {}) {
  const point = state.points[index];
  point.view = viewCoords;
  point.raw = state.view === "raw" ? [...viewCoords] : null;
  point.seq += 1;
  point.zoom = Math.round(state.scale * 1000) / 1000;
  point.placedView = state.view;
  point.refined = null;
  point.refineError = null;
  point.use = manual ? "click" : "refined";
  clearRefusalFor(index);
  if (manual) {
    if (state.view !== "raw") convertToRaw(index);
  } else {
    refine(index);
  }
}

function searchRadius() {
  // a click at a low zoom is less exact: look a little farther for the feature it meant
  return Math.min(16, Math.max(6, 10 / state.scale));
}

function refine(index) {
  const point = state.points[index];
  const seq = point.seq;
  const view = state.view;
  point.refining = true;
  const body = { point: POINTS[index].key, px: point.view, view, search_px: Math.round(searchRadius() * 10) / 10 };
  const job = call("POST", `/api/runs/${state.runId}/frames/${state.frame.frame}/refine`, body).then((res) => {
    if (point.seq !== seq) return null;
    point.refining = false;
    if (res.ok) {
      point.raw = res.data.click_px;
      point.refined = {
        raw: res.data.refined_px,
        view: view === state.view ? res.data.refined_view_px : null,
        shift: res.data.shift_px,
        sigma: res.data.sigma_px,
      };
      if (view !== state.view) refreshViewCoords();
    } else {
      point.refineError = reason(res.data, "could not refine");
      handleAuth(res.status);
      if (!point.raw && view !== "raw") return convertToRaw(index);
    }
    afterPointsChanged();
    return null;
  });
  track(job);
}

function convertToRaw(index) {
  const point = state.points[index];
  const seq = point.seq;
  const view = point.placedView || state.view;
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
      Object.assign(point, newPoint(), { seq: point.seq + 1 });
      state.armed = index;
    } else {
      point.raw = raw;
    }
    afterPointsChanged();
  });
  return track(job);
}

/** After a view change: every click and refined point from raw pixels into the new view. */
export async function refreshViewCoords() {
  const wanted = [];
  state.points.forEach((p) => {
    if (p.raw) wanted.push([p, "click", p.raw]);
    if (p.refined) wanted.push([p, "refined", p.refined.raw]);
  });
  if (!wanted.length) return;
  if (state.view === "raw") {
    wanted.forEach(([p, what, raw]) => { if (what === "click") p.view = [...raw]; else p.refined.view = [...raw]; });
    afterPointsChanged();
    return;
  }
  const view = state.view;
  const seqs = wanted.map(([p]) => p.seq);
  const res = await call("POST", `/api/runs/${state.runId}/views/${view}/from-raw`, { points: wanted.map(([, , raw]) => raw) });
  if (!res.ok || view !== state.view) return;
  wanted.forEach(([p, what], k) => {
    if (p.seq !== seqs[k]) return;
    if (what === "click") p.view = res.data.points[k];
    else if (p.refined) p.refined.view = res.data.points[k];
  });
  afterPointsChanged();
}

/** Arrow keys: move the position the label takes; the point keeps that exact position (a click). */
export function nudge(dx, dy, big) {
  const point = state.points[state.selected];
  const from = point && usedView(point);
  if (!from) return;
  const now = performance.now();
  if (!(state.lastNudge.index === state.selected && now - state.lastNudge.at < 800)) pushHistory();
  state.lastNudge = { at: now, index: state.selected };
  const step = (state.scale >= HIGH_ZOOM ? 0.1 : 1) * (big ? 10 : 1);
  setPoint(state.selected, [from[0] + dx * step, from[1] + dy * step], { manual: true });
  afterPointsChanged();
}

/** K: the selected point takes its raw click instead of the refined point, or back. */
export function toggleUse(index = state.selected) {
  const point = state.points[index];
  if (!point || !isPlaced(point)) return;
  pushHistory();
  point.use = point.use === "refined" ? "click" : "refined";
  clearRefusalFor(index);
  afterPointsChanged();
}

export function removePoint(index) {
  const point = state.points[index];
  if (!isPlaced(point)) return;
  pushHistory();
  state.points[index] = { ...newPoint(), seq: point.seq + 1 };
  state.armed = index;
  clearRefusalFor(index);
  afterPointsChanged();
}

export function resetPoints() {
  state.points = POINTS.map(newPoint);
  state.history = [];
  state.future = [];
  state.selected = 0;
  state.armed = 0;
  state.editing = null;
}

/** The stored points of a label (raw pixels) as page points: clicks, refined points, which is used. */
export function pointsFromLabel(label) {
  const clicks = [label.crosshair_px, ...label.corners_px];
  return clicks.map((raw, i) => {
    const stored = label.points && label.points[i];
    const point = { ...newPoint(), raw, use: "click" };
    if (stored) {
      point.use = stored.used;
      point.zoom = stored.zoom;
      point.placedView = stored.view;
      if (stored.refined_px) point.refined = { raw: stored.refined_px, view: null, shift: stored.shift_px, sigma: stored.sigma_px };
      else point.refineError = stored.refine_reason;
    }
    return point;
  });
}
