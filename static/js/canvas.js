// Shared canvas plumbing: device-pixel-ratio sizing, redraw on demand (one per animation frame),
// and draw-time statistics that tests and the lead read from `window.gg.drawStats`.

export class DrawStats {
  constructor() { this.count = 0; this.lastMs = 0; this.maxMs = 0; this.totalMs = 0; }
  add(ms) { this.count++; this.lastMs = ms; this.totalMs += ms; if (ms > this.maxMs) this.maxMs = ms; }
  get meanMs() { return this.count ? this.totalMs / this.count : 0; }
  toJSON() { return { count: this.count, lastMs: this.lastMs, maxMs: this.maxMs, meanMs: this.meanMs }; }
}

export class CanvasPlot {
  /** @param {HTMLCanvasElement} canvas */
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.width = 0;
    this.height = 0;
    this.dpr = 1;
    this.stats = new DrawStats();
    this._pending = false;
    // The observer also fires once right away (after subclass constructors have run).
    new ResizeObserver(() => this._resize()).observe(canvas);
  }

  _resize() {
    const rect = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(rect.width)), h = Math.max(1, Math.round(rect.height));
    if (w === this.width && h === this.height && dpr === this.dpr) return;
    this.width = w; this.height = h; this.dpr = dpr;
    this.canvas.width = Math.round(w * dpr);
    this.canvas.height = Math.round(h * dpr);
    this.onResize();
    this.requestDraw();
  }

  onResize() {}

  requestDraw() {
    if (this._pending) return;
    this._pending = true;
    requestAnimationFrame(() => {
      this._pending = false;
      const t0 = performance.now();
      this.ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
      this.draw(this.ctx);
      this.stats.add(performance.now() - t0);
    });
  }

  draw(_ctx) {}
}
