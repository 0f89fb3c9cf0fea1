// The four points (P5, P1, P2, P3): placing, nudging, undo/redo history, and raw <-> view conversion.
//
// Clicks are kept in the shown view's pixels for drawing and in RAW-frame pixels (converted by the
// server, exact) for storage, whatever view was shown.

import { request as call, detailText as reason } from "../js/api.js";
import { afterPointsChanged, handleAuth, showMessage, updatePanel } from "./panel.js";
import { HIGH_ZOOM, POINTS, state } from "./state.js";

export function snapshot() {
  return { view: state.view, points: state.points.map((p) => ({ raw: p.raw && [...p.raw], view: p.view && [...p.view] })) };
}

export function pushHistory() {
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
  const index = state.points.findIndex((p) => !p.view && !p.raw);
  return index === -1 ? null : index;
}

export function setPoint(index, viewCoords) {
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

export async function refreshViewCoords() {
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

export function nudge(dx, dy, big) {
  const point = state.points[state.selected];
  if (!point || !point.view) return;
  const now = performance.now();
  if (!(state.lastNudge.index === state.selected && now - state.lastNudge.at < 800)) pushHistory();
  state.lastNudge = { at: now, index: state.selected };
  const step = (state.scale >= HIGH_ZOOM ? 0.1 : 1) * (big ? 10 : 1);
  setPoint(state.selected, [point.view[0] + dx * step, point.view[1] + dy * step]);
  afterPointsChanged();
}

export function resetPoints() {
  state.points = POINTS.map(() => ({ raw: null, view: null, seq: 0 }));
  state.history = [];
  state.future = [];
  state.selected = 0;
  state.armed = 0;
  state.editing = null;
}
