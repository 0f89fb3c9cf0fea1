// Small DOM renderers: the runs list, the run header, the live tiles, the error table.

export const $ = (id) => document.getElementById(id);

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c !== null && c !== undefined) node.append(c);
  return node;
}

/** Server times are naive UTC ISO strings. */
export function parseTime(text) {
  if (!text) return null;
  return new Date(/[zZ]|[+-]\d\d:\d\d$/.test(text) ? text : `${text}Z`);
}

export function relativeTime(date) {
  if (!date) return "";
  const s = (Date.now() - date.getTime()) / 1000;
  if (s < 45) return "just now";
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return date.toLocaleDateString();
}

export function runTitle(run) {
  return run.name || run.source || `run ${run.id}`;
}

const fmt = (v, digits) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(digits));

export function renderRuns(list, runs, selectedId, onSelect) {
  const items = runs.map((run) => {
    const started = parseTime(run.started_at);
    const frames = run.frames ? `${run.frames.toLocaleString()} frames` : "";
    return el("li", {
      class: run.id === selectedId ? "selected" : "",
      dataset: { runId: String(run.id), status: run.status },
      title: run.description || run.source,
      onclick: () => onSelect(run.id),
    },
    el("span", { class: "run-name" }, `#${run.id} ${runTitle(run)}`),
    el("span", { class: "badge", dataset: { status: run.status } }, run.status),
    el("span", { class: "run-meta" }, [run.source, relativeTime(started), frames].filter(Boolean).join(" · ")));
  });
  list.replaceChildren(...items);
}

export function renderRunHead(run) {
  $("run-title").textContent = run ? `#${run.id} ${runTitle(run)}` : "No run selected";
  const badge = $("run-status");
  badge.hidden = !run;
  if (run) { badge.textContent = run.status; badge.dataset.status = run.status; }
  $("run-source").textContent = run ? run.description || run.source : "";
  const running = run && run.status === "running";
  $("stop-button").hidden = !running;
  for (const [id, ext] of [["export-csv", "csv"], ["export-tum", "tum"]]) {
    const a = $(id);
    a.hidden = !run;
    if (run) { a.href = `/api/runs/${run.id}/poses.${ext}`; a.setAttribute("download", `run-${run.id}-poses.${ext}`); }
  }
  const err = $("run-error");
  err.hidden = !(run && run.error);
  if (run && run.error) err.textContent = run.error;
}

export function renderTiles(store, run) {
  const i = store.length - 1;
  const hasRow = i >= 0;
  $("v-x").textContent = hasRow ? fmt(store.x[i] * 1000, 1) : "—";
  $("v-y").textContent = hasRow ? fmt(store.y[i] * 1000, 1) : "—";
  $("v-theta").textContent = hasRow ? fmt(store.theta[i], 2) : "—";
  // the pose's one-sigma errors under each value ("mm ± 0.04")
  const sigma = (value, digits, unit) => (hasRow && Number.isFinite(value) ? `${unit} ± ${fmt(value, digits)}` : unit);
  $("v-sigma-x").textContent = sigma(store.sigmaX[i], 3, "mm");
  $("v-sigma-y").textContent = sigma(store.sigmaY[i], 3, "mm");
  $("v-sigma-theta").textContent = sigma(store.sigmaTheta[i], 3, "deg");
  const pill = $("v-status");
  const status = hasRow ? store.statusName(i) : "";
  pill.textContent = status || "—";
  pill.dataset.status = status;
  const reason = hasRow ? store.reasonName(i) : "";
  const anchoring = hasRow ? (store.anchored[i] ? "anchored" : "not anchored yet") : "—";
  $("v-anchored").textContent = reason ? `${anchoring} · ${reason.replace("_", " ")}` : anchoring;
  const live = run && run.live;
  $("v-fps").textContent = live ? fmt(live.frames_per_s, 1) : "—";
  $("v-frame").textContent = hasRow ? `frame ${store.frame[i]}` : "frame —";
  $("v-latency").textContent = live ? fmt(live.latency_ms, 1) : "—";
  $("v-latency-p95").textContent = live ? `ms · p95 ${fmt(live.latency_p95_ms, 1)}` : "ms";
  // a frame's arrival to its pose's broadcast (null before the first frame); whole ms fit the tile
  const path = live && live.arrival_to_broadcast_p50_ms != null;
  $("v-path").textContent = path ? fmt(live.arrival_to_broadcast_p50_ms, 1) : "—";
  $("v-path-tail").textContent = path
    ? `p95 ${fmt(live.arrival_to_broadcast_p95_ms, 0)} · p99 ${fmt(live.arrival_to_broadcast_p99_ms, 0)} ms`
    : "ms";
  $("v-dropped").textContent = run ? String(live ? live.dropped : run.dropped ?? 0) : "—";
  $("v-unreadable").textContent = run ? `${run.unreadable ?? 0} unreadable` : "frames";
}

/**
 * The run's error figures from GET /api/runs/{id}/score (see docs/labeling.md for the shape).
 * Accepts rows as a list of {axis, bias, mae, p95, p99, max} or as a mapping axis -> figures.
 */
export function renderScore(container, score) {
  if (!score || score.n_labeled_frames === 0) return false;
  const table = score.table || score;
  let rows = table && (table.rows || table.axes);
  if (rows && !Array.isArray(rows)) rows = Object.entries(rows).map(([axis, v]) => ({ axis, ...v }));
  if (!Array.isArray(rows) || !rows.length) return false;
  const cols = [["bias", "bias"], ["mae", "MAE"], ["p95", "95th"], ["p99", "99th"], ["max", "max"]];
  const unit = (axis) => (/theta|head/i.test(axis) ? "°" : " mm");
  const head = el("tr", {}, el("th", {}, "axis"), ...cols.map(([, label]) => el("th", {}, label)));
  const body = rows.map((r) => {
    const axis = r.axis || r.name || "";
    return el("tr", {}, el("td", {}, `${axis}${unit(axis)}`),
      ...cols.map(([key]) => el("td", {}, fmt(r[key] ?? r[`${key}_mm`] ?? r[`${key}_deg`], 2))));
  });
  const foot = [];
  const n = score.n_labeled_frames ?? table.n_frames;
  if (n !== undefined) foot.push(`${n} labelled frames`);
  if (score.n_labels !== undefined) foot.push(`${score.n_labels} labels`);
  const coverage = table.coverage ?? score.coverage;
  if (coverage !== undefined && coverage !== null) foot.push(`coverage ${(coverage * 100).toFixed(1)} %`);
  const wrong = table.wrong_squares ?? score.wrong_squares;
  if (wrong !== undefined) foot.push(`${wrong} wrong squares`);
  const cdf = score.links && score.links.cdf_png;
  container.replaceChildren(el("table", { class: "errors" }, el("thead", {}, head), el("tbody", {}, ...body)),
    el("div", { class: "score-foot" }, foot.join(" · ")),
    cdf ? loadingFigure(cdf, "CDF of the absolute errors against the labels") : null);
  return true;
}

/** An image with a "drawing the figure…" placeholder until it has loaded (or a note if it fails).
 * ``src`` carries the figures' version, so an unchanged figure comes from the browser's cache. */
export function loadingFigure(src, alt) {
  const holder = el("div", { class: "figure-holder loading" }, el("span", { class: "figure-note" }, "drawing the figure…"));
  const img = el("img", { class: "score-figure", alt });
  img.addEventListener("load", () => { holder.classList.remove("loading"); holder.querySelector(".figure-note")?.remove(); });
  img.addEventListener("error", () => { holder.classList.remove("loading"); holder.querySelector(".figure-note").textContent = "the figure could not be drawn"; });
  img.src = src;
  holder.prepend(img);
  return holder;
}

function duration(seconds) {
  if (!(seconds >= 0)) return "—";
  const h = Math.floor(seconds / 3600), m = Math.floor((seconds % 3600) / 60), s = Math.floor(seconds % 60);
  return h ? `${h} h ${m} min` : m ? `${m} min ${s} s` : `${s} s`;
}

/** Facts about the run under the camera image. */
export function renderRunDetails(container, run, store) {
  if (!run) { container.replaceChildren(); return; }
  const started = parseTime(run.started_at), stopped = parseTime(run.stopped_at);
  const end = stopped || (run.status === "running" ? new Date() : null);
  const span = store.length > 1 ? store.t[store.length - 1] - store.t[0] : null;
  const items = [
    ["started", started ? started.toLocaleString([], { dateStyle: "short", timeStyle: "short" }) : "—"],
    ["wall time", started && end ? duration((end - started) / 1000) : "—"],
    ["drive time", span === null ? "—" : `${span.toFixed(1)} s`],
    ["frames", (run.frames ?? 0).toLocaleString()],
    ["with a pose", (run.poses ?? 0).toLocaleString()],
    ["kept frames", (run.kept_frames ?? 0).toLocaleString()],
    ["anchored at", run.anchored_at_frame === null || run.anchored_at_frame === undefined ? "not yet" : `frame ${run.anchored_at_frame}`],
    ["source rate", run.source_fps ? `${run.source_fps.toFixed(2)} frames/s` : "as fast as it is read"],
  ];
  if (run.live) items.push(["live viewers", String(run.live.ws_clients)]);
  container.replaceChildren(...items.flatMap(([k, v]) => [el("dt", {}, k), el("dd", { class: "mono" }, v)]));
}
