// x, y and heading over time: three stacked panels sharing the time axis. Decimated per pixel
// column (first / min / max / last of the samples in each column), so drawing costs O(samples)
// with a path of at most 4 points per column whatever the run's length. Hover shows values.
// Each panel's range is robust: a few wild values do not flatten the rest (they are drawn as
// marks at the panel's edge and counted in a note); the left margin fits the widest tick label.

import { CanvasPlot } from "./canvas.js";

const SERIES = [
  { key: "x", label: "x (mm)", scale: 1000, color: "#2563eb" },
  { key: "y", label: "y (mm)", scale: 1000, color: "#7c3aed" },
  { key: "theta", label: "heading (°)", scale: 1, color: "#ea580c" },
];
const MARGIN = { left: 64, right: 18, top: 8, bottom: 26, gap: 10 };
const ROBUST_Q = 0.05; // the range covers the 5th..95th percentile ...
const ROBUST_PAD = 1.0; // ... widened by its span each way; values beyond are "off scale"
const ROBUST_SAMPLES = 4096; // percentiles from at most this many evenly spaced samples

/** [lo, hi] (scaled units) holding the values' bulk, or the full range when nothing is wild,
 * and how many samples lie outside it. */
function robustRange(values, n, scale, isAngle) {
  const stride = Math.max(1, Math.floor(n / ROBUST_SAMPLES));
  const sample = [];
  for (let i = 0; i < n; i += stride) { const v = values[i]; if (v === v) sample.push(v * scale); }
  if (!sample.length) return { lo: -1, hi: 1, clipped: 0 };
  sample.sort((a, b) => a - b);
  const at = (q) => sample[Math.min(sample.length - 1, Math.max(0, Math.round(q * (sample.length - 1))))];
  let min = Infinity, max = -Infinity;
  for (let i = 0; i < n; i++) { const v = values[i]; if (v === v) { if (v < min) min = v; if (v > max) max = v; } }
  min *= scale; max *= scale;
  if (isAngle && max - min > 270) return { lo: -180, hi: 180, clipped: 0 };
  const q0 = at(ROBUST_Q), q1 = at(1 - ROBUST_Q);
  const span = Math.max(q1 - q0, 1e-6);
  const lo = Math.max(min, q0 - ROBUST_PAD * span), hi = Math.min(max, q1 + ROBUST_PAD * span);
  if (lo <= min && hi >= max) return { lo: min, hi: max, clipped: 0 };
  let clipped = 0;
  for (let i = 0; i < n; i++) { const v = values[i] * scale; if (v < lo || v > hi) clipped++; }
  return { lo, hi, clipped };
}

/** Tick labels with the decimals their step needs (no 0.30000000000000004). */
function tickLabel(v, step) {
  const decimals = Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9)));
  return v.toFixed(decimals);
}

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
function aggregate(values, t, n, t0, k, cols, isAngle, breaks) {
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
    const brk = gap || breaks[i] === 1 || (isAngle && Math.abs(v - prev) > 180);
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
    this.left = MARGIN.left;
    this.clipped = {}; // per series: samples drawn off scale at the last draw (read by tests)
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
    const breaks = st.segmentBreaks(); // gaps and restarts (a looping drive) break the lines
    const agg = SERIES.map((series, s) => aggregate(st[series.key], st.t, st.length, t0, k, cols, s === 2, breaks));
    return { agg, cols };
  }

  draw(ctx) {
    const W = this.width, H = this.height;
    ctx.clearRect(0, 0, W, H);
    const st = this.store;
    const panelH = (H - MARGIN.top - MARGIN.bottom - 2 * MARGIN.gap) / 3;
    ctx.font = "11px system-ui, sans-serif";
    // ranges and ticks first: the left margin must fit the widest tick label
    const scales = SERIES.map((series, s) => {
      const r = robustRange(st[series.key], st.length, series.scale, s === 2);
      const pad = Math.max((r.hi - r.lo) * 0.08, 0.5);
      const lo = r.lo - pad, hi = r.hi + pad;
      const ticks = niceTicks(lo, hi, Math.max(3, Math.floor(panelH / 22)));
      const step = ticks.length > 1 ? ticks[1] - ticks[0] : Math.max(hi - lo, 1e-6);
      return { lo, hi, clipped: r.clipped, ticks, labels: ticks.map((v) => tickLabel(v, step)) };
    });
    const widest = Math.max(...scales.flatMap((sc) => sc.labels.map((l) => ctx.measureText(l).width)));
    this.left = Math.max(MARGIN.left, Math.ceil(widest) + 30);
    const plotW = W - this.left - MARGIN.right;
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
      this._panel(ctx, SERIES[s], agg[s], cols, top, panelH, plotW, scales[s]);
    }
    // time axis: labels kept inside the canvas (the last one right-aligned at the edge)
    ctx.fillStyle = "#64748b";
    ctx.textBaseline = "top";
    const ticks = niceTicks(0, t1 - t0, Math.max(2, Math.floor(plotW / 90)));
    const tStep = ticks.length > 1 ? ticks[1] - ticks[0] : 1;
    for (const v of ticks) {
      const x = this.left + (v / (t1 - t0)) * plotW;
      const label = tickLabel(v, tStep);
      const half = ctx.measureText(label).width / 2;
      ctx.textAlign = x + half > W - 2 ? "right" : "center";
      ctx.fillText(label, x + half > W - 2 ? W - 2 : x, H - MARGIN.bottom + 6);
    }
    ctx.textAlign = "right";
    ctx.fillText("t (s)", this.left - 8, H - MARGIN.bottom + 6);
    if (this.hoverX !== null) this._hover(ctx, t0, t1, plotW, panelH);
  }

  _panel(ctx, series, a, cols, top, h, plotW, range) {
    const { lo, hi } = range;
    const L = this.left;
    const yOf = (v) => top + h - ((v * series.scale - lo) / (hi - lo)) * h;
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(L, top, plotW, h);
    ctx.strokeStyle = "#e2e8f0";
    ctx.lineWidth = 1;
    ctx.fillStyle = "#64748b";
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    range.ticks.forEach((v, k) => {
      const y = Math.round(top + h - ((v - lo) / (hi - lo)) * h) + 0.5;
      if (y < top - 0.5 || y > top + h + 0.5) return;
      ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(L + plotW, y); ctx.stroke();
      ctx.fillText(range.labels[k], L - 6, Math.min(Math.max(y, top + 5), top + h - 5));
    });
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
    if (range.clipped) {
      // values off scale: a mark at the edge of the panel where each column leaves it
      ctx.fillStyle = "#dc2626";
      const scaleOf = series.scale;
      for (let c = 0; c < cols; c++) {
        if (!a.has[c]) continue;
        const x = L + c + 0.5;
        if (a.max[c] * scaleOf > hi) ctx.fillRect(x - 1, top, 2, 4);
        if (a.min[c] * scaleOf < lo) ctx.fillRect(x - 1, top + h - 4, 2, 4);
      }
    }
    ctx.restore();
    if (range.clipped) {
      const note = `${range.clipped} point${range.clipped === 1 ? "" : "s"} off scale`;
      ctx.font = "11px system-ui, sans-serif";
      const w = ctx.measureText(note).width + 10;
      ctx.fillStyle = "rgba(254, 242, 242, 0.95)";
      ctx.fillRect(L + plotW - w - 4, top + 4, w, 16);
      ctx.fillStyle = "#b91c1c";
      ctx.textAlign = "right";
      ctx.textBaseline = "middle";
      ctx.fillText(note, L + plotW - 9, top + 12);
    }
    this.clipped = this.clipped || {};
    this.clipped[series.key] = range.clipped;
  }

  _hover(ctx, t0, t1, plotW, panelH) {
    const st = this.store;
    const x = this.hoverX;
    if (x < this.left || x > this.left + plotW) return;
    const t = t0 + ((x - this.left) / plotW) * (t1 - t0);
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
    const bx = Math.min(Math.max(this.left, x + 8), this.left + plotW - w);
    ctx.fillStyle = "rgba(15,23,42,0.88)";
    ctx.fillRect(bx, MARGIN.top + 2, w, 18);
    ctx.fillStyle = "#fff";
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    ctx.fillText(text, bx + 6, MARGIN.top + 11);
  }
}
