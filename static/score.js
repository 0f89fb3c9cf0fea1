// GroundGazer score page: the paper's error table for a run's estimates against its hand labels,
// the annotators' agreement, the error figures and the worst frames (linked back to the labeler).
// Data: GET /api/runs/{id}/score (documented in docs/labeling.md).

import { detailText, request } from "./js/api.js";

const $ = (id) => document.getElementById(id);
const AXES = [["x", "x", "mm"], ["y", "y", "mm"], ["theta", "θ", "°"]];
const STATS = ["bias", "mae", "p95", "p99", "max"];
const REFRESH_MS = 10000;

let runId = null;
let timer = null;

function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

function fmt(value, digits) {
  return value === null || value === undefined || Number.isNaN(value) ? "—" : Number(value).toFixed(digits);
}

function renderTable(score) {
  const rows = score.table.rows;
  const body = AXES.map(([key, label, unit]) => {
    const digits = key === "theta" ? 3 : 2;
    const ours = STATS.map((s) => {
      const v = rows[key][s];
      const paper = score.paper[key][s];
      const cls = v === null || s === "bias" ? "" : Math.abs(v) <= Math.abs(paper) ? "better" : "worse";
      return `<td class="${cls}">${fmt(v, digits)}</td>`;
    }).join("");
    const paper = STATS.map((s) => `<td>${fmt(score.paper[key][s], 2)}</td>`).join("");
    return `<tr data-axis="${key}"><td>${label} <span class="muted small">${unit}</span></td>${ours}</tr>` +
      `<tr class="paper"><td>paper</td>${paper}</tr>`;
  }).join("");
  $("score-body").innerHTML = score.n_labeled_frames
    ? body
    : `<tr><td colspan="6" class="empty-note">No labels in this run yet — <a href="/label?run=${score.run_id}">label some frames</a>.</td></tr>`;
  $("stat-frames").textContent = String(score.n_labeled_frames);
  $("stat-labels").textContent = String(score.n_labels);
  $("stat-coverage").textContent = score.table.coverage === null ? "—" : `${(score.table.coverage * 100).toFixed(1)}%`;
  $("stat-wrong").textContent = String(score.table.wrong_squares);
  const marks = score.unlabelable || { frames: 0, by_reason: {} };
  $("stat-unlabelable").textContent = String(marks.frames);
  $("stat-unlabelable").parentElement.title = Object.entries(marks.by_reason)
    .filter(([, n]) => n).map(([reason, n]) => `${reason.replace("_", " ")}: ${n}`).join(", ") || "no frame marked";
  const links = score.links;
  $("links").innerHTML = [
    [links.errors_csv, "per-frame errors (CSV)"],
    [links.labels_csv, "labels (CSV)"],
    [`/label?run=${score.run_id}`, "open the labeler"],
  ].map(([href, text]) => `<a href="${href}">${text}</a>`).join("");
}

function renderAgreement(agreement) {
  const p = agreement.pairwise;
  $("agreement-body").innerHTML = [["x", p.x_mm, "mm", 2], ["y", p.y_mm, "mm", 2], ["distance", p.distance_mm, "mm", 2], ["θ", p.theta_deg, "°", 3]]
    .map(([name, s, unit, d]) => `<tr><td>${name} <span class="muted small">${unit}</span></td><td>${fmt(s.mean, d)}</td><td>${fmt(s.p95, d)}</td><td>${fmt(s.max, d)}</td></tr>`)
    .join("");
  $("agreement-note").textContent = agreement.n_pairs
    ? `${agreement.n_pairs} pair(s) on ${agreement.n_multi_frames} frame(s); annotators: ${agreement.annotators.join(", ")}.`
    : `No frame has two annotators yet (${agreement.annotators.length} annotator(s)). Ask a second person to label the same run.`;
  $("agreement-frames").innerHTML = agreement.frames.length
    ? agreement.frames.map((f) => `<tr><td><a href="/label?run=${runId}&frame=${f.frame}">${f.frame}</a></td><td>${escapeHtml(f.annotators.join(", "))}</td>` +
        `<td>${fmt(f.max_distance_mm, 2)}</td><td>${fmt(f.spread_theta_deg, 3)}</td></tr>`).join("")
    : `<tr><td colspan="4" class="empty-note">—</td></tr>`;
}

function loadingFigure(src, alt) {
  // a placeholder ("drawing the figure…") until the image has loaded, a note if it fails
  const holder = document.createElement("div");
  holder.className = "figure-holder loading";
  const note = document.createElement("span");
  note.className = "figure-note";
  note.textContent = "drawing the figure…";
  const img = document.createElement("img");
  img.alt = alt;
  img.addEventListener("load", () => { holder.classList.remove("loading"); note.remove(); });
  img.addEventListener("error", () => { holder.classList.remove("loading"); note.textContent = "the figure could not be drawn"; });
  img.src = src;
  holder.append(img, note);
  return holder;
}

function renderFigures(score) {
  const links = score.links;
  if (!links.cdf_png) {
    $("figures").innerHTML = `<div class="empty-note">No labelled frame with an estimate yet.</div>`;
    return;
  }
  // the links carry the figures' version: unchanged figures come from the browser's cache
  $("figures").replaceChildren(
    loadingFigure(links.errors_png, "Errors over time"),
    loadingFigure(links.cdf_png, "CDF of absolute errors"),
  );
}

function renderWorst(score) {
  $("worst-body").innerHTML = score.worst.length
    ? score.worst.map((w) => `<tr><td>${w.frame}</td><td>${fmt(w.t, 2)}</td><td>${fmt(w.e_x_mm, 2)}</td><td>${fmt(w.e_y_mm, 2)}</td>` +
        `<td>${fmt(w.e_theta_deg, 3)}</td><td>${escapeHtml(w.status)}${w.wrong_square ? " · wrong square" : ""}</td>` +
        `<td><a href="${w.label_url}">check in the labeler</a></td></tr>`).join("")
    : `<tr><td colspan="7" class="empty-note">—</td></tr>`;
}

let lastKey = "";

async function refresh() {
  if (!runId) return;
  const res = await request("GET", `/api/runs/${runId}/score`);
  if (!res.ok) {
    $("message").hidden = false;
    $("message").textContent = detailText(res.data, `Could not load the score (${res.status}).`);
    return;
  }
  $("message").hidden = true;
  const score = res.data;
  renderTable(score);
  renderAgreement(score.agreement);
  renderWorst(score);
  const key = score.figures_version || `${score.n_labels}:${JSON.stringify(score.table.rows)}`;
  if (key !== lastKey) renderFigures(score); // figures only when something changed
  lastKey = key;
  $("updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
}

async function loadRuns(preferred) {
  const res = await request("GET", "/api/runs?limit=200");
  const runs = (res.ok && res.data && res.data.data) || [];
  const select = $("run-select");
  if (!runs.length) {
    select.innerHTML = `<option value="">no runs yet</option>`;
    return null;
  }
  select.innerHTML = runs.map((r) => `<option value="${r.id}">#${r.id} ${escapeHtml(r.name || r.source)} · ${r.status}</option>`).join("");
  const chosen = runs.find((r) => String(r.id) === String(preferred)) || runs[0];
  select.value = String(chosen.id);
  return chosen.id;
}

function choose(id) {
  runId = id;
  lastKey = "";
  $("nav-label").href = `/label?run=${id}`;
  history.replaceState(null, "", `/score?run=${id}`);
  refresh();
}

$("run-select").addEventListener("change", (event) => choose(event.target.value));
$("refresh-btn").addEventListener("click", refresh);
document.addEventListener("visibilitychange", () => { if (!document.hidden) refresh(); });
window.addEventListener("focus", refresh);

async function main() {
  const id = await loadRuns(new URLSearchParams(location.search).get("run"));
  if (id === null) {
    $("score-body").innerHTML = `<tr><td colspan="6" class="empty-note">No runs yet.</td></tr>`;
    return;
  }
  choose(id);
  timer = setInterval(() => { if (!document.hidden) refresh(); }, REFRESH_MS);
}

main();
void timer;
