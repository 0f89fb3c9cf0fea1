// The trajectory on the floor grid: chessboard squares from the run's floor map, markers, the
// trajectory coloured by status (decimated in screen space: a point closer than DECIMATE_PX to
// the last drawn one is skipped), the current pose as an arrow. Drag pans, the wheel zooms around
// the cursor, double-click fits. World frame W: x right, y up (metres); drawn in CSS pixels.

import { CanvasPlot } from "./canvas.js";
import { STATUSES, STATUS_COLORS } from "./store.js";

const DECIMATE_PX = 0.75;
const FLOOR_BLUE = "#2f5cbe";
const FLOOR_WHITE = "#f4f6fa";

export class FloorPlot extends CanvasPlot {
  /** @param {HTMLCanvasElement} canvas @param {import("./store.js").PoseStore} store */
  constructor(canvas, store, { readout, onUserPan } = {}) {
    super(canvas);
    this.store = store;
    this.floor = null;
    this.scale = 200; // CSS px per metre
    this.ox = 40; // screen position of the world origin
    this.oy = 400;
    this.follow = true;
    this.readout = readout || null;
    this.onUserPan = onUserPan || (() => {});
    this.fitted = false;
    this.drawnPoints = 0;
    this.segments = 0; // separate pieces of line drawn (gaps and restarts split it; read by tests)
    this._bindPointer();
  }

  setFloor(floor) {
    this.floor = floor;
    this.fitted = false;
    this.fit();
  }

  toScreen(x, y) { return [this.ox + x * this.scale, this.oy - y * this.scale]; }
  toWorld(sx, sy) { return [(sx - this.ox) / this.scale, (this.oy - sy) / this.scale]; }

  onResize() { if (!this.fitted) this.fit(); }

  /** Fit the floor (or, without a floor map, the trajectory) into the canvas. */
  fit() {
    let bounds = null;
    if (this.floor) {
      const s = this.floor.square_size_m;
      bounds = [0, 0, this.floor.columns * s, this.floor.rows * s];
    } else if (this.store.length) {
      bounds = this._trajectoryBounds();
    }
    if (!bounds || this.width < 10) { this.requestDraw(); return; }
    const [x0, y0, x1, y1] = bounds;
    const pad = 24;
    const w = Math.max(x1 - x0, 0.2), h = Math.max(y1 - y0, 0.2);
    this.scale = Math.min((this.width - 2 * pad) / w, (this.height - 2 * pad) / h);
    this.ox = (this.width - w * this.scale) / 2 - x0 * this.scale;
    this.oy = (this.height + h * this.scale) / 2 + y0 * this.scale;
    this.fitted = true;
    this.requestDraw();
  }

  _trajectoryBounds() {
    const { x, y, length } = this.store;
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (let i = 0; i < length; i++) {
      const xi = x[i];
      if (Number.isNaN(xi)) continue;
      if (xi < x0) x0 = xi; if (xi > x1) x1 = xi;
      const yi = y[i];
      if (yi < y0) y0 = yi; if (yi > y1) y1 = yi;
    }
    return Number.isFinite(x0) ? [x0 - 0.1, y0 - 0.1, x1 + 0.1, y1 + 0.1] : null;
  }

  /** Keep the current pose in view while following (recentres when it leaves the middle 70%). */
  keepInView() {
    if (!this.follow) return;
    const i = this.store.lastWithPose();
    if (i < 0) return;
    const [sx, sy] = this.toScreen(this.store.x[i], this.store.y[i]);
    const mx = this.width * 0.15, my = this.height * 0.15;
    if (sx < mx || sx > this.width - mx || sy < my || sy > this.height - my) {
      this.ox += this.width / 2 - sx;
      this.oy += this.height / 2 - sy;
    }
  }

  _bindPointer() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener("pointerdown", (e) => {
      drag = { x: e.clientX, y: e.clientY, moved: false };
      c.setPointerCapture(e.pointerId);
      c.parentElement.classList.add("dragging");
    });
    c.addEventListener("pointermove", (e) => {
      const rect = c.getBoundingClientRect();
      this._showReadout(e.clientX - rect.left, e.clientY - rect.top);
      if (!drag) return;
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      if (!drag.moved && Math.abs(dx) + Math.abs(dy) < 3) return;
      if (!drag.moved) this.onUserPan();
      drag.moved = true;
      this.ox += dx; this.oy += dy;
      drag.x = e.clientX; drag.y = e.clientY;
      this.fitted = false;
      this.requestDraw();
    });
    const end = (e) => {
      drag = null;
      c.parentElement.classList.remove("dragging");
      if (c.hasPointerCapture(e.pointerId)) c.releasePointerCapture(e.pointerId);
    };
    c.addEventListener("pointerup", end);
    c.addEventListener("pointercancel", end);
    c.addEventListener("pointerleave", () => { if (this.readout) this.readout.textContent = ""; });
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const rect = c.getBoundingClientRect();
      const sx = e.clientX - rect.left, sy = e.clientY - rect.top;
      const factor = Math.exp(-e.deltaY * (e.deltaMode === 1 ? 0.05 : 0.0015));
      const next = Math.min(2e5, Math.max(5, this.scale * factor));
      const k = next / this.scale;
      this.ox = sx - (sx - this.ox) * k;
      this.oy = sy - (sy - this.oy) * k;
      this.scale = next;
      this.fitted = false;
      this._showReadout(sx, sy);
      this.requestDraw();
    }, { passive: false });
    c.addEventListener("dblclick", () => this.fit());
  }

  _showReadout(sx, sy) {
    if (!this.readout) return;
    const [x, y] = this.toWorld(sx, sy);
    this.readout.textContent = `x ${(x * 1000).toFixed(1)} mm   y ${(y * 1000).toFixed(1)} mm`;
  }

  draw(ctx) {
    ctx.clearRect(0, 0, this.width, this.height);
    ctx.fillStyle = "#eef1f6";
    ctx.fillRect(0, 0, this.width, this.height);
    if (this.floor) this._drawFloor(ctx);
    this._drawAxes(ctx);
    this._drawTrajectory(ctx);
    this._drawCurrentPose(ctx);
    this._drawScaleBar(ctx);
  }

  _drawFloor(ctx) {
    const f = this.floor;
    const s = f.square_size_m;
    const px = s * this.scale;
    const [gx0, gy1] = this.toScreen(0, 0);
    const [gx1, gy0] = this.toScreen(f.columns * s, f.rows * s);
    ctx.fillStyle = FLOOR_WHITE;
    ctx.fillRect(gx0, gy0, gx1 - gx0, gy1 - gy0);
    const [wx0, wy1] = this.toWorld(0, this.height);
    const [wx1, wy0] = this.toWorld(this.width, 0);
    const i0 = Math.max(0, Math.floor(wx0 / s)), i1 = Math.min(f.columns - 1, Math.floor(wx1 / s));
    const j0 = Math.max(0, Math.floor(wy1 / s)), j1 = Math.min(f.rows - 1, Math.floor(wy0 / s));
    const evenBlue = (f.even_color || "blue") === "blue";
    ctx.fillStyle = FLOOR_BLUE;
    if (px < 1.5) {
      // Squares under ~1 px: a flat mix of the two colours reads better than aliasing.
      ctx.globalAlpha = 0.5;
      ctx.fillRect(gx0, gy0, gx1 - gx0, gy1 - gy0);
      ctx.globalAlpha = 1;
    } else {
      ctx.beginPath();
      for (let j = j0; j <= j1; j++) {
        for (let i = i0; i <= i1; i++) {
          if (((i + j) % 2 === 0) !== evenBlue) continue;
          const [sx, sy] = this.toScreen(i * s, (j + 1) * s);
          ctx.rect(sx, sy, px, px);
        }
      }
      ctx.fill();
    }
    ctx.strokeStyle = "rgba(15, 23, 42, 0.35)";
    ctx.lineWidth = 1;
    ctx.strokeRect(gx0 + 0.5, gy0 + 0.5, gx1 - gx0 - 1, gy1 - gy0 - 1);
    this._drawMarkers(ctx, f, px);
  }

  _drawMarkers(ctx, f, px) {
    const markers = f.markers || [];
    if (!markers.length || px < 6) return;
    const s = f.square_size_m;
    ctx.save();
    ctx.font = `${Math.min(12, Math.max(9, px * 0.16))}px ui-monospace, Menlo, Consolas, monospace`;
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    for (const m of markers) {
      const [i, j] = m.square;
      const size = (m.size_m ?? 0.6 * s) * this.scale;
      const [cx, cy] = this.toScreen((i + 0.5) * s, (j + 0.5) * s);
      ctx.save();
      ctx.translate(cx, cy);
      ctx.rotate(-((m.up_deg ?? 90) - 90) * Math.PI / 180);
      ctx.fillStyle = "#1e293b";
      ctx.fillRect(-size / 2, -size / 2, size, size);
      ctx.fillStyle = "#f8fafc";
      const inner = size * 0.28;
      ctx.fillRect(-size / 2 + inner * 0.35, -size / 2 + inner * 0.35, inner, inner); // top-left finder: shows orientation
      ctx.fillStyle = "#ef4444";
      ctx.fillRect(-size / 2, -size / 2 - Math.max(1.5, size * 0.05), size, Math.max(1.5, size * 0.05)); // top edge
      ctx.restore();
      if (px >= 44) {
        ctx.fillStyle = "#0f172a";
        ctx.fillText(m.payload, cx, cy + size / 2 + 3);
      }
    }
    ctx.restore();
  }

  _drawAxes(ctx) {
    const [sx, sy] = this.toScreen(0, 0);
    const len = 36;
    ctx.save();
    ctx.lineWidth = 2;
    ctx.strokeStyle = "#dc2626";
    ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(sx + len, sy); ctx.stroke();
    ctx.strokeStyle = "#16a34a";
    ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(sx, sy - len); ctx.stroke();
    ctx.fillStyle = "#0f172a";
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillText("x", sx + len + 3, sy + 4);
    ctx.fillText("y", sx - 4, sy - len - 4);
    ctx.restore();
  }

  _drawTrajectory(ctx) {
    const st = this.store;
    const n = st.length;
    const { x, y, status } = st;
    const paths = STATUSES.map(() => new Path2D());
    const ends = new Int32Array(STATUSES.length).fill(-1); // last point index each path ends at
    const scale = this.scale, ox = this.ox, oy = this.oy;
    const w = this.width, h = this.height;
    const breaks = st.segmentBreaks(); // gaps and restarts (a looping drive) break the line too
    let lastI = -1, lastSx = 0, lastSy = 0, drawn = 0, segments = 0, joined = false;
    for (let i = 0; i < n; i++) {
      const xi = x[i];
      if (Number.isNaN(xi)) { lastI = -1; continue; } // a frame without a pose breaks the line
      const sx = ox + xi * scale, sy = oy - y[i] * scale;
      if (lastI < 0 || breaks[i]) { lastI = i; lastSx = sx; lastSy = sy; joined = false; continue; }
      const dx = sx - lastSx, dy = sy - lastSy;
      const isLast = i === n - 1 || Number.isNaN(x[i + 1]) || breaks[i + 1] === 1;
      if (!isLast && dx * dx + dy * dy < DECIMATE_PX * DECIMATE_PX) continue;
      const offscreen = (lastSx < -50 && sx < -50) || (lastSx > w + 50 && sx > w + 50) || (lastSy < -50 && sy < -50) || (lastSy > h + 50 && sy > h + 50);
      if (!offscreen) {
        const s = status[i];
        const path = paths[s];
        if (ends[s] !== lastI) path.moveTo(lastSx, lastSy);
        path.lineTo(sx, sy);
        ends[s] = i;
        drawn++;
        if (!joined) { segments++; joined = true; }
      }
      lastI = i; lastSx = sx; lastSy = sy;
    }
    ctx.save();
    ctx.lineWidth = 2.25;
    ctx.lineJoin = "round";
    ctx.lineCap = "round";
    // A thin white halo keeps the line readable on blue squares.
    for (let s = 0; s < STATUSES.length; s++) {
      if (ends[s] < 0) continue;
      ctx.strokeStyle = "rgba(255,255,255,0.7)";
      ctx.lineWidth = 4.5;
      ctx.stroke(paths[s]);
    }
    for (let s = 0; s < STATUSES.length; s++) {
      if (ends[s] < 0) continue;
      ctx.strokeStyle = STATUS_COLORS[STATUSES[s]];
      ctx.lineWidth = 2.25;
      ctx.stroke(paths[s]);
    }
    ctx.restore();
    this.drawnPoints = drawn;
    this.segments = segments;
  }

  _drawCurrentPose(ctx) {
    const i = this.store.lastWithPose();
    if (i < 0) return;
    const [sx, sy] = this.toScreen(this.store.x[i], this.store.y[i]);
    const a = -this.store.theta[i] * Math.PI / 180; // screen y points down
    ctx.save();
    ctx.translate(sx, sy);
    ctx.rotate(a);
    ctx.beginPath();
    ctx.moveTo(16, 0);
    ctx.lineTo(-8, 8);
    ctx.lineTo(-4, 0);
    ctx.lineTo(-8, -8);
    ctx.closePath();
    ctx.fillStyle = "#0f172a";
    ctx.strokeStyle = "#ffffff";
    ctx.lineWidth = 2;
    ctx.stroke();
    ctx.fill();
    ctx.beginPath();
    ctx.arc(0, 0, 2.5, 0, Math.PI * 2);
    ctx.fillStyle = STATUS_COLORS[this.store.statusName(this.store.length - 1)] || "#fff";
    ctx.fill();
    ctx.restore();
  }

  _drawScaleBar(ctx) {
    const targetPx = 100;
    const metres = targetPx / this.scale;
    const pow = 10 ** Math.floor(Math.log10(metres));
    const nice = [1, 2, 5, 10].map((k) => k * pow).find((v) => v * this.scale >= targetPx * 0.6) || pow;
    const px = nice * this.scale;
    const x0 = 14, y0 = 30;
    ctx.save();
    ctx.fillStyle = "rgba(255,255,255,0.85)";
    ctx.fillRect(x0 - 6, y0 - 20, px + 12, 26);
    ctx.strokeStyle = "#0f172a";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x0, y0 - 4); ctx.lineTo(x0, y0); ctx.lineTo(x0 + px, y0); ctx.lineTo(x0 + px, y0 - 4);
    ctx.stroke();
    ctx.fillStyle = "#0f172a";
    ctx.font = "11px system-ui, sans-serif";
    const label = nice >= 1 ? `${nice} m` : nice >= 0.01 ? `${Math.round(nice * 100)} cm` : `${+(nice * 1000).toPrecision(2)} mm`;
    ctx.fillText(label, x0, y0 - 8);
    ctx.restore();
  }
}
