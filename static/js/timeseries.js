// x, y and heading over time: three stacked panels sharing the time axis. Decimated per pixel
// column (first / min / max / last of the samples in each column), so drawing costs O(samples)
// with a path of at most 4 points per column whatever the run's length. Hover shows values.

import { CanvasPlot } from "./canvas.js";

const SERIES = [
  { key: "x", label: "x (mm)", scale: 1000, color: "#2563eb" },
  { key: "y", label: "y (mm)", scale: 1000, color: "#7c3aed" },
  { key: "theta", label: "heading (°)", scale: 1, color: "#ea580c" },
];
const MARGIN = { left: 64, right: 14, top: 8, bottom: 26, gap: 10 };

function niceTicks(lo, hi, count) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const raw = span / count;
  const pow = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((k) => k * pow).find((s) => s >= raw) || pow * 10;
  const ticks = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) ticks.push(+v.toPrecision(12));
  if (ticks.length < 2 && count < 12) return niceTicks(lo, hi, count * 2); // short panels: at least two labels
  return ticks;
}

/**
 * One series per pixel column: first / min / max / last of the finite samples in each column.
 * Frames without a pose break the line where the gap is visible (over 1.5 px); an angle that
 * wraps (a jump over 180 deg) always does.
 */
function aggregate(values, t, n, t0, k, cols, isAngle) {
  const a = {
    first: new Float64Array(cols), last: new Float64Array(cols),
    min: new Float64Array(cols), max: new Float64Array(cols),
    has: new Uint8Array(cols),
    breakBefore: new Uint8Array(cols), // do not join this column to the previous one
    wrapInside: new Uint8Array(cols), // the angle wrapped inside this column: no min-max bar
    lo: Infinity, hi: -Infinity,
  };
  const { first, last, min, max, has, breakBefore, wrapInside } = a;
  const minGapS = 1.5 / k;
  let prev = NaN, prevT = -Infinity, gap = false, lo = Infinity, hi = -Infinity;
  for (let i = 0; i < n; i++) {
    const v = values[i];
    if (v !== v) { gap = true; continue; } // NaN: no pose
    const ti = t[i];
    if (gap && ti - prevT < minGapS) gap = false;
    const brk = gap || (isAngle && Math.abs(v - prev) > 180);
    let c = ((ti - t0) * k) | 0;
    if (c >= cols) c = cols - 1; else if (c < 0) c = 0;
    if (!has[c]) {
      has[c] = 1; first[c] = v; min[c] = v; max[c] = v;
      if (brk) breakBefore[c] = 1;
    } else {
      if (brk) { wrapInside[c] = 1; first[c] = v; }
      if (v < min[c]) min[c] = v; else if (v > max[c]) max[c] = v;
    }
    last[c] = v;
    if (v < lo) lo = v;
    if (v > hi) hi = v;
    gap = false; prev = v; prevT = ti;
  }
  a.lo = lo; a.hi = hi;
  return a;
}

export class TimeSeries extends CanvasPlot {
  constructor(canvas, store) {
    super(canvas);
    this.store = store;
    this.hoverX = null;
    canvas.addEventListener("pointermove", (e) => {
      const rect = canvas.getBoundingClientRect();
      this.hoverX = e.clientX - rect.left;
      this.requestDraw();
    });
    canvas.addEventListener("pointerleave", () => { this.hoverX = null; this.requestDraw(); });
  }

  _columns(width, t0, t1) {
    const st = this.store;
    const cols = Math.max(1, Math.floor(width));
    const k = cols / Math.max(t1 - t0, 1e-9);
    const agg = SERIES.map((series, s) => aggregate(st[series.key], st.t, st.length, t0, k, cols, s === 2));
    return { agg, cols };
  }

  draw(ctx) {
    const W = this.width, H = this.height;
    ctx.clearRect(0, 0, W, H);
    const st = this.store;
    const plotW = W - MARGIN.left - MARGIN.right;
    const panelH = (H - MARGIN.top - MARGIN.bottom - 2 * MARGIN.gap) / 3;
    ctx.font = "11px system-ui, sans-serif";
    if (st.length < 1 || plotW < 20 || panelH < 20) {
      ctx.fillStyle = "#94a3b8";
      ctx.textAlign = "center";
      ctx.fillText("No poses yet", W / 2, H / 2);
      return;
    }
    const t0 = st.t[0], t1 = Math.max(st.t[st.length - 1], t0 + 1e-3);
    const { agg, cols } = this._columns(plotW, t0, t1);
    for (let s = 0; s < 3; s++) {
      const top = MARGIN.top + s * (panelH + MARGIN.gap);
      this._panel(ctx, SERIES[s], agg[s], cols, top, panelH, plotW, s === 2);
    }
    // time axis
    ctx.fillStyle = "#64748b";
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    const ticks = niceTicks(0, t1 - t0, Math.max(2, Math.floor(plotW / 90)));
    for (const v of ticks) {
      const x = MARGIN.left + (v / (t1 - t0)) * plotW;
      ctx.fillText(`${v}`, x, H - MARGIN.bottom + 6);
    }
    ctx.textAlign = "right";
    ctx.fillText("t (s)", MARGIN.left - 8, H - MARGIN.bottom + 6);
    if (this.hoverX !== null) this._hover(ctx, t0, t1, plotW, panelH);
  }

  _panel(ctx, series, a, cols, top, h, plotW, isTheta) {
    let lo = a.lo * series.scale, hi = a.hi * series.scale;
    if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
    if (isTheta && hi - lo > 270) { lo = -180; hi = 180; }
    const pad = Math.max((hi - lo) * 0.08, isTheta ? 0.5 : 0.5);
    lo -= pad; hi += pad;
    const L = MARGIN.left;
    const yOf = (v) => top + h - ((v * series.scale - lo) / (hi - lo)) * h;
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(L, top, plotW, h);
    ctx.strokeStyle = "#e2e8f0";
    ctx.lineWidth = 1;
    ctx.fillStyle = "#64748b";
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (const v of niceTicks(lo, hi, Math.max(3, Math.floor(h / 22)))) {
      const y = Math.round(top + h - ((v - lo) / (hi - lo)) * h) + 0.5;
      ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(L + plotW, y); ctx.stroke();
      ctx.fillText(`${v}`, L - 6, y);
    }
    ctx.strokeRect(L + 0.5, top + 0.5, plotW - 1, h - 1);
    ctx.save();
    ctx.translate(12, top + h / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.fillStyle = "#334155";
    ctx.fillText(series.label, 0, 0);
    ctx.restore();
    ctx.save();
    ctx.beginPath();
    ctx.rect(L, top, plotW, h);
    ctx.clip();
    ctx.beginPath();
    let open = false;
    for (let c = 0; c < cols; c++) {
      if (!a.has[c]) continue; // empty columns (fewer samples than pixels) are bridged
      const x = L + c + 0.5;
      if (open && !a.breakBefore[c]) ctx.lineTo(x, yOf(a.first[c])); else ctx.moveTo(x, yOf(a.first[c]));
      if (a.wrapInside[c]) ctx.moveTo(x, yOf(a.last[c]));
      else if (a.min[c] !== a.max[c]) { ctx.lineTo(x, yOf(a.min[c])); ctx.lineTo(x, yOf(a.max[c])); }
      ctx.lineTo(x, yOf(a.last[c]));
      open = true;
    }
    ctx.strokeStyle = series.color;
    ctx.lineWidth = 1.5;
    ctx.lineJoin = "round";
    ctx.stroke();
    ctx.restore();
  }

  _hover(ctx, t0, t1, plotW, panelH) {
    const st = this.store;
    const x = this.hoverX;
    if (x < MARGIN.left || x > MARGIN.left + plotW) return;
    const t = t0 + ((x - MARGIN.left) / plotW) * (t1 - t0);
    let lo = 0, hi = st.length - 1;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (st.t[mid] < t) lo = mid + 1; else hi = mid; }
    const i = lo;
    ctx.strokeStyle = "rgba(15,23,42,0.4)";
    ctx.setLineDash([3, 3]);
    ctx.beginPath(); ctx.moveTo(x + 0.5, MARGIN.top); ctx.lineTo(x + 0.5, MARGIN.top + 3 * panelH + 2 * MARGIN.gap); ctx.stroke();
    ctx.setLineDash([]);
    const fmt = (v, k, d) => (Number.isNaN(v) ? "—" : (v * k).toFixed(d));
    const text = `t ${(st.t[i] - t0).toFixed(2)} s · frame ${st.frame[i]} · x ${fmt(st.x[i], 1000, 1)} · y ${fmt(st.y[i], 1000, 1)} mm · θ ${fmt(st.theta[i], 1, 2)}° · ${st.statusName(i)}`;
    ctx.font = "11px ui-monospace, Menlo, Consolas, monospace";
    const w = ctx.measureText(text).width + 12;
    const bx = Math.min(Math.max(MARGIN.left, x + 8), MARGIN.left + plotW - w);
    ctx.fillStyle = "rgba(15,23,42,0.88)";
    ctx.fillRect(bx, MARGIN.top + 2, w, 18);
    ctx.fillStyle = "#fff";
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    ctx.fillText(text, bx + 6, MARGIN.top + 11);
  }
}
