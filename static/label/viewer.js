// The frame viewer: zoom/pan transform, pixel-exact drawing of the image and the four points (the
// click, its refined point and the shift between them), the cursor, and the loupe.
//
// Coordinates: image pixels follow OpenCV (the centre of the top-left pixel is (0, 0)); the raster
// pixel i covers [i - 0.5, i + 0.5].  On screen: x = tx + (u + 0.5) * scale.

import { usedView, usesRefined } from "./points.js";
import { $, HIT_RADIUS, LOUPE_SCALE, MAX_SCALE, POINTS, VIEW_NAMES, state } from "./state.js";

export const viewerEl = $("viewer");
export const canvas = $("canvas");
const ctx = canvas.getContext("2d");
const loupe = $("loupe");
const loupeCtx = loupe.getContext("2d");
const LOUPE_SIZE = 176; // css px
const LOUPE_MARGIN = 12;

export function toScreen([u, v]) {
  return [state.tx + (u + 0.5) * state.scale, state.ty + (v + 0.5) * state.scale];
}

export function toImage(x, y) {
  return [(x - state.tx) / state.scale - 0.5, (y - state.ty) / state.scale - 0.5];
}

export function viewerSize() {
  return [viewerEl.clientWidth, viewerEl.clientHeight];
}

export function fitScale() {
  const [cw, ch] = viewerSize();
  const [w, h] = state.imageSize;
  return w && h ? Math.min(cw / w, ch / h) * 0.98 : 1;
}

/** Show the box [u0, v0, u1, v1] (view pixels) as large as it fits, centred. */
export function fitBox(box) {
  const [cw, ch] = viewerSize();
  if (!state.imageSize[0]) return;
  state.scale = Math.min(MAX_SCALE, Math.min(cw / (box[2] - box[0]), ch / (box[3] - box[1])) * 0.98);
  state.tx = cw / 2 - ((box[0] + box[2]) / 2 + 0.5) * state.scale;
  state.ty = ch / 2 - ((box[1] + box[3]) / 2 + 0.5) * state.scale;
  draw();
}

/** The whole frame, or (given view points) the box around them with a margin. */
export function fit(points = null) {
  const [w, h] = state.imageSize;
  if (!w) return;
  let box = [-0.5, -0.5, w - 0.5, h - 0.5];
  if (points && points.length) {
    const us = points.map((p) => p[0]);
    const vs = points.map((p) => p[1]);
    const pad = Math.max(40, 0.35 * Math.max(Math.max(...us) - Math.min(...us), Math.max(...vs) - Math.min(...vs)));
    box = [Math.min(...us) - pad, Math.min(...vs) - pad, Math.max(...us) + pad, Math.max(...vs) + pad];
  }
  fitBox(box);
}

/** The frame's overview: the crosshair's neighbourhood (where all four points are), else the frame. */
export function overview() {
  const focus = state.frame && state.frame.focus && state.frame.focus[state.view];
  if (focus) fitBox(focus.box);
  else fit();
}

export function zoomAt(x, y, factor) {
  const next = Math.min(MAX_SCALE, Math.max(fitScale() * 0.5, state.scale * factor));
  const [u, v] = toImage(x, y);
  state.scale = next;
  state.tx = x - (u + 0.5) * next;
  state.ty = y - (v + 0.5) * next;
  draw();
}

/** The screen point zooms should keep still: the cursor, or the viewer's centre. */
export function zoomAnchor() {
  if (state.cursor) return [state.cursor.x, state.cursor.y];
  const [cw, ch] = viewerSize();
  return [cw / 2, ch / 2];
}

/** Z: from the overview to the detail zoom at the cursor, and back (remembering a zoom chosen there). */
export function toggleDetail() {
  if (!state.image) return;
  const [x, y] = zoomAnchor();
  if (state.scale >= state.detailZoom * 0.75) {
    state.detailZoom = Math.max(2, state.scale);
    overview();
  } else {
    zoomAt(x, y, state.detailZoom / state.scale);
  }
}

// ---------------------------------------------------------------------------------------- drawing
export function resizeCanvas() {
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

export function draw() {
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
    drawPoints(ctx, toScreen, state.scale, true);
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

function drawPoints(target, project, scale, labels) {
  const shown = state.points.map((p) => { const v = usedView(p); return v ? project(v) : null; });
  const [, p1, p2, p3] = shown;
  target.save();
  target.lineWidth = 1.5;
  if (p1 && p2) drawEdge(target, p1, p2, POINTS[2].color, true);
  if (p1 && p3) drawEdge(target, p1, p3, POINTS[3].color, false);
  if (p1 && p2 && p3) {
    // the square's fourth corner implied by the three points (a shape check for the eye)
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
  state.points.forEach((point, i) => {
    if (!shown[i]) return;
    drawRefinement(target, point, i, project, shown[i], labels);
    drawMarker(target, shown[i], i, scale, point, labels);
  });
  target.restore();
}

/** The click beside the refined point: a small ring joined by a dashed line, and the shift in px. */
function drawRefinement(target, point, index, project, at, labels) {
  const color = POINTS[index].color;
  const other = usesRefined(point) ? point.view : point.refined && point.refined.view;
  if (!other) return;
  const [ox, oy] = project(other);
  target.save();
  target.strokeStyle = color;
  target.lineWidth = 1;
  if (Math.hypot(ox - at[0], oy - at[1]) > 2) {
    target.setLineDash([3, 3]);
    target.beginPath();
    target.moveTo(ox, oy);
    target.lineTo(at[0], at[1]);
    target.stroke();
    target.setLineDash([]);
  }
  target.beginPath();
  if (usesRefined(point)) {
    target.arc(ox, oy, 3, 0, 2 * Math.PI); // the raw click
  } else {
    target.rect(ox - 3, oy - 3, 6, 6); // the refined point the label does not take
  }
  target.stroke();
  target.restore();
  if (!labels || !point.refined) return;
  const text = usesRefined(point) ? `↦ ${point.refined.shift.toFixed(2)} px` : "raw click (K: refined)";
  target.font = "11px ui-monospace, Menlo, monospace";
  target.fillStyle = "rgba(0, 0, 0, 0.75)";
  target.fillText(text, at[0] + 13, at[1] + 16);
  target.fillStyle = "#f8fafc";
  target.fillText(text, at[0] + 12, at[1] + 15);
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

function drawMarker(target, [x, y], index, scale, point, labels) {
  const selected = index === state.selected;
  const color = POINTS[index].color;
  const r = selected ? 9 : 7;
  target.lineWidth = selected ? 2.5 : 1.5;
  target.strokeStyle = "rgba(0, 0, 0, 0.7)";
  target.beginPath();
  target.arc(x, y, r + 1, 0, 2 * Math.PI);
  target.stroke();
  target.strokeStyle = color;
  if (point.refining) target.setLineDash([3, 3]);
  target.beginPath();
  target.arc(x, y, r, 0, 2 * Math.PI);
  target.stroke();
  target.setLineDash([]);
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
  if (!labels) return;
  const name = POINTS[index].key + (point.refineError && !point.refined ? " !" : "");
  target.font = "600 12px ui-monospace, Menlo, monospace";
  target.fillStyle = "rgba(0, 0, 0, 0.75)";
  target.fillText(name, x + r + 5, y - r - 2);
  target.fillStyle = color;
  target.fillText(name, x + r + 4, y - r - 3);
}

export function isPlacing() {
  return state.image && state.cursor && !state.drag && state.armed !== null && hitTest(state.cursor.x, state.cursor.y) === null;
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

/** The loupe: what is under the cursor at a fixed LOUPE_SCALE, in the viewer corner farthest from
 * the cursor (so it never covers the point being placed); hidden where the view already magnifies
 * as much (it would only repeat the view). */
function drawLoupe() {
  const show = state.image && state.cursor && (isPlacing() || state.drag?.kind === "point") && state.scale < LOUPE_SCALE / 2;
  loupe.hidden = !show;
  if (!show) return;
  const size = LOUPE_SIZE;
  const dpr = window.devicePixelRatio || 1;
  if (loupe.width !== size * dpr) {
    loupe.width = size * dpr;
    loupe.height = size * dpr;
  }
  const { x, y } = state.cursor;
  const magnification = LOUPE_SCALE;
  const [u, v] = toImage(x, y);
  const tx = size / 2 - (u + 0.5) * magnification;
  const ty = size / 2 - (v + 0.5) * magnification;
  loupeCtx.setTransform(dpr, 0, 0, dpr, 0, 0);
  loupeCtx.fillStyle = "#000";
  loupeCtx.fillRect(0, 0, size, size);
  const region = drawImageRegion(loupeCtx, magnification, tx, ty, size, size);
  if (region && magnification >= 14) drawPixelGrid(loupeCtx, region, magnification, tx, ty, size, size);
  drawPoints(loupeCtx, ([pu, pv]) => [tx + (pu + 0.5) * magnification, ty + (pv + 0.5) * magnification], magnification, false);
  loupeCtx.strokeStyle = "rgba(255, 255, 255, 0.9)";
  loupeCtx.lineWidth = 1;
  loupeCtx.beginPath();
  const c = size / 2 + 0.5;
  loupeCtx.moveTo(c, c - 14); loupeCtx.lineTo(c, c - 3);
  loupeCtx.moveTo(c, c + 3); loupeCtx.lineTo(c, c + 14);
  loupeCtx.moveTo(c - 14, c); loupeCtx.lineTo(c - 3, c);
  loupeCtx.moveTo(c + 3, c); loupeCtx.lineTo(c + 14, c);
  loupeCtx.stroke();
  const [left, top] = loupeCorner(x, y);
  loupe.style.left = `${left}px`;
  loupe.style.top = `${top}px`;
}

/** Top-left corner (css px) of the loupe: the viewer corner farthest from the cursor, below the prompt
 * and above the HUD. */
export function loupeCorner(x, y) {
  const [cw, ch] = viewerSize();
  const lefts = [LOUPE_MARGIN, cw - LOUPE_SIZE - LOUPE_MARGIN];
  const tops = [56, ch - LOUPE_SIZE - 48];
  let best = null;
  for (const left of lefts) {
    for (const top of tops) {
      const d = Math.hypot(left + LOUPE_SIZE / 2 - x, top + LOUPE_SIZE / 2 - y);
      if (!best || d > best.d) best = { left, top, d };
    }
  }
  return [best.left, best.top];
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

export function hitTest(x, y) {
  let best = null;
  state.points.forEach((p, i) => {
    const at = usedView(p);
    if (!at) return;
    const [sx, sy] = toScreen(at);
    const d = Math.hypot(sx - x, sy - y);
    if (d <= HIT_RADIUS && (best === null || d < best.d)) best = { i, d };
  });
  return best ? best.i : null;
}
