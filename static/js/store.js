// A run's poses as growable typed columns, ordered by frame (NaN where a frame has no pose).

export const STATUSES = ["measured", "tracked", "predicted", "lost", "unreadable"];
export const STATUS_COLORS = {
  measured: "#22c55e",
  tracked: "#0f766e",
  predicted: "#f59e0b",
  lost: "#dc2626",
  unreadable: "#64748b",
};
const STATUS_CODE = Object.fromEntries(STATUSES.map((s, i) => [s, i]));
// Why a pose is less than a normal measurement (the pose's ``reason``; "" for none).
export const REASONS = ["", "ambiguous", "inconsistent", "no_floor", "no_lattice", "no_laser", "marker_only"];
const REASON_CODE = Object.fromEntries(REASONS.map((r, i) => [r, i]));

export const GAP_S = 1.0; // no pose for longer than this: the line breaks
export const JUMP_M = 0.3; // a step longer than this ...
export const JUMP_MPS = 3.0; // ... at more than this speed is a restart, not motion: the line breaks

// Every column of a row, with its typed array: the one list that allocating, inserting and
// adopting walk, so that no column is left behind (sigmas and reasons once were).
const COLUMNS = [
  ["frame", Int32Array],
  ["t", Float64Array],
  ["x", Float64Array],
  ["y", Float64Array],
  ["theta", Float64Array],
  ["status", Uint8Array],
  ["anchored", Uint8Array],
  ["sigmaX", Float64Array], // one-sigma errors, mm / deg (NaN: none)
  ["sigmaY", Float64Array],
  ["sigmaTheta", Float64Array],
  ["reason", Uint8Array],
];

export class PoseStore {
  constructor(capacity = 1024) {
    this.length = 0;
    this.version = 0; // bumps on every change (plots redraw when it moves)
    this._alloc(capacity);
  }

  _alloc(capacity) {
    const old = this.length ? this : null;
    const grow = (Type, prev) => {
      const next = new Type(capacity);
      if (prev) next.set(prev.subarray(0, this.length));
      return next;
    };
    for (const [name, Type] of COLUMNS) this[name] = grow(Type, old && this[name]);
    this.capacity = capacity;
  }

  clear() {
    this.length = 0;
    this.version++;
  }

  get lastFrame() { return this.length ? this.frame[this.length - 1] : -1; }
  get lastT() { return this.length ? this.t[this.length - 1] : null; }

  /** Index of the row with this frame, or -(insertion point) - 1. */
  find(frame) {
    let lo = 0, hi = this.length - 1;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      const f = this.frame[mid];
      if (f === frame) return mid;
      if (f < frame) lo = mid + 1; else hi = mid - 1;
    }
    return -lo - 1;
  }

  _write(i, p) {
    this.frame[i] = p.frame;
    this.t[i] = p.t;
    this.x[i] = p.x_m ?? NaN;
    this.y[i] = p.y_m ?? NaN;
    this.theta[i] = p.theta_deg ?? NaN;
    this.status[i] = STATUS_CODE[p.status] ?? 3;
    this.anchored[i] = p.anchored === false ? 0 : 1;
    this.sigmaX[i] = p.sigma_x_mm ?? NaN;
    this.sigmaY[i] = p.sigma_y_mm ?? NaN;
    this.sigmaTheta[i] = p.sigma_theta_deg ?? NaN;
    this.reason[i] = REASON_CODE[p.reason ?? ""] ?? 0;
  }

  reasonName(i) { return REASONS[this.reason[i]] || ""; }

  /** Row i as a pose object with the CSV fields (what ``upsert`` takes). */
  row(i) {
    const num = (v) => (Number.isNaN(v) ? null : v);
    return {
      frame: this.frame[i], t: this.t[i], x_m: num(this.x[i]), y_m: num(this.y[i]), theta_deg: num(this.theta[i]),
      status: this.statusName(i), anchored: !!this.anchored[i], sigma_x_mm: num(this.sigmaX[i]),
      sigma_y_mm: num(this.sigmaY[i]), sigma_theta_deg: num(this.sigmaTheta[i]), reason: this.reasonName(i),
    };
  }

  /** Add or replace poses (objects with the CSV fields); appending in frame order is O(1) each. */
  upsert(poses) {
    if (!poses.length) return;
    if (this.length + poses.length > this.capacity) {
      this._alloc(Math.max(this.capacity * 2, this.length + poses.length));
    }
    for (const p of poses) {
      if (this.length === 0 || p.frame > this.frame[this.length - 1]) {
        this._write(this.length++, p);
        continue;
      }
      const i = this.find(p.frame);
      if (i >= 0) { this._write(i, p); continue; }
      const at = -i - 1; // rare: a late row in the middle
      for (const [name] of COLUMNS) this[name].copyWithin(at + 1, at, this.length);
      this._write(at, p);
      this.length++;
    }
    this.version++;
  }

  /** Take over another store's rows (a reloaded history) without changing identity. */
  adopt(other) {
    for (const [name] of COLUMNS) this[name] = other[name];
    this.capacity = other.capacity;
    this.length = other.length;
    this.version++;
  }

  statusName(i) { return STATUSES[this.status[i]]; }

  /**
   * 1 where row i must not be joined to the previous row with a pose: frames missing between
   * them, more than GAP_S seconds between them, or a jump no robot makes (a looping drive that
   * started over): farther than JUMP_M and faster than JUMP_MPS.  Cached per store version.
   */
  segmentBreaks() {
    if (this._breaks && this._breaksVersion === this.version && this._breaks.length >= this.length) return this._breaks;
    const n = this.length;
    const breaks = new Uint8Array(n);
    let prev = -1;
    for (let i = 0; i < n; i++) {
      if (Number.isNaN(this.x[i])) continue;
      if (prev >= 0) {
        const dt = this.t[i] - this.t[prev];
        const d = Math.hypot(this.x[i] - this.x[prev], this.y[i] - this.y[prev]);
        if (this.frame[i] - this.frame[prev] > 1 && this.frame[i] - this.frame[prev] > i - prev) breaks[i] = 1; // rows missing
        else if (dt > GAP_S || dt < 0) breaks[i] = 1;
        else if (d > JUMP_M && d > JUMP_MPS * Math.max(dt, 1e-3)) breaks[i] = 1;
      }
      prev = i;
    }
    this._breaks = breaks;
    this._breaksVersion = this.version;
    return breaks;
  }

  /** The last row that has a position, or -1. */
  lastWithPose() {
    for (let i = this.length - 1; i >= 0; i--) if (!Number.isNaN(this.x[i])) return i;
    return -1;
  }
}
