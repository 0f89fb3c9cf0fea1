// The frame viewer: zoom/pan transform, pixel-exact drawing of the image and the four points, cursor and loupe.
//
// Coordinates: image pixels follow OpenCV (the centre of the top-left pixel is (0, 0)); the raster
// pixel i covers [i - 0.5, i + 0.5].  On screen: x = tx + (u + 0.5) * scale.

import { $, HIT_RADIUS, MAX_SCALE, POINTS, VIEW_NAMES, state } from "./state.js";

export const viewerEl = $("viewer");
export const canvas = $("canvas");
const ctx = canvas.getContext("2d");
const loupe = $("loupe");
const loupeCtx = loupe.getContext("2d");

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

export function fit(points = null) {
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

export function zoomAt(x, y, factor) {
  const next = Math.min(MAX_SCALE, Math.max(fitScale() * 0.5, state.scale * factor));
  const [u, v] = toImage(x, y);
  state.scale = next;
  state.tx = x - (u + 0.5) * next;
  state.ty = y - (v + 0.5) * next;
  draw();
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

export function isPlacing() {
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

export function hitTest(x, y) {
  let best = null;
  state.points.forEach((p, i) => {
    if (!p.view) return;
    const [sx, sy] = toScreen(p.view);
    const d = Math.hypot(sx - x, sy - y);
    if (d <= HIT_RADIUS && (best === null || d < best.d)) best = { i, d };
  });
  return best ? best.i : null;
}
