// The side panel: point list (click, refined point, which one the label takes), buttons' enabled
// state, the prompt, messages (a refusal goes as soon as a point it is about moves) and progress.

import { isPlaced, usedRaw, usesRefined } from "./points.js";
import { $, POINTS, state } from "./state.js";
import { draw } from "./viewer.js";

export function afterPointsChanged() {
  updatePanel();
  draw();
}

function pointStatus(point) {
  if (!isPlaced(point)) return ["not placed", "empty"];
  if (point.refining) return ["refining…", "busy"];
  if (usesRefined(point)) return [`refined · moved ${point.refined.shift.toFixed(2)} px · ±${point.refined.sigma.toFixed(2)} px`, "refined"];
  if (point.refined) return ["raw click (K: take the refined point)", "click"];
  if (point.refineError) return [`raw click: ${point.refineError}`, "warn"];
  return ["raw click", "click"];
}

export function updatePanel() {
  const list = $("points");
  list.replaceChildren(
    ...POINTS.map((meta, i) => {
      const point = state.points[i];
      const li = document.createElement("li");
      li.className = i === state.selected ? "selected" : "";
      li.dataset.index = String(i);
      li.title = `${meta.hint} — press ${i + 1} to (re)place, K to switch between the refined point and your click`;
      const used = usedRaw(point);
      const coord = used ? `${used[0].toFixed(2)}, ${used[1].toFixed(2)}` : isPlaced(point) ? "converting…" : "not placed";
      const [status, kind] = pointStatus(point);
      li.innerHTML = `<kbd>${i + 1}</kbd><span class="name" style="color:${meta.color}">${meta.key}</span>` +
        `<span class="coord ${used ? "" : "empty"}">${coord}</span><span class="swatch" style="background:${meta.color}"></span>` +
        (isPlaced(point) ? `<span class="status ${kind}"></span>` : "") +
        (i === state.armed ? `<span class="hint">${meta.hint}</span>` : "");
      const statusEl = li.querySelector(".status");
      if (statusEl) statusEl.textContent = status;
      li.addEventListener("click", () => select(i, true));
      return li;
    }),
  );
  $("undo-btn").disabled = !state.history.length;
  $("redo-btn").disabled = !state.future.length;
  $("submit-btn").disabled = !state.frame || state.submitting || !state.points.every(isPlaced);
  $("prev-btn").disabled = previousFrame() === null;
  updatePrompt();
}

/** The frame shown before the one on screen in this session (the browser history's), or null. */
export function previousFrame() {
  return state.visitIndex > 0 ? state.visited[state.visitIndex - 1] : null;
}

export function updatePrompt() {
  const prompt = $("prompt");
  prompt.classList.remove("done");
  if (!state.runId) { prompt.textContent = "Pick a run to start labelling"; return; }
  if (!state.frame) { prompt.textContent = state.doneText || "Loading…"; return; }
  if (state.armed !== null) {
    const point = state.points[state.armed];
    const text = isPlaced(point)
      ? `${POINTS[state.armed].key} selected: click to move it (${POINTS[state.armed].hint}), or nudge with the arrow keys`
      : POINTS[state.armed].prompt;
    prompt.innerHTML = `<span class="dot" style="background:${POINTS[state.armed].color}"></span>${text}`;
    return;
  }
  prompt.classList.add("done");
  prompt.textContent = state.editing
    ? `Editing your label (version ${state.editing.version}) — adjust, then Enter replaces it`
    : "All four points placed — check the refined points, Enter to submit";
}

export function select(index, arm) {
  state.selected = index;
  if (arm) state.armed = index;
  afterPointsChanged();
}

export function showMessage(kind, text, action = null) {
  const box = $("message");
  state.refusal = null;
  if (!text) { box.hidden = true; return; }
  box.className = `message ${kind}`;
  box.textContent = text;
  if (action) {
    const button = document.createElement("button");
    button.className = "btn small";
    button.textContent = action.label;
    button.addEventListener("click", action.run);
    box.append(document.createElement("br"), button);
  }
  box.hidden = false;
}

/** A refusal about some points: shown until one of them moves (or the square is changed). */
export function showRefusal(text, field) {
  showMessage("error", text);
  const named = [...new Set((text.match(/\bP[1235]\b/g) || []).map((name) => POINTS.findIndex((p) => p.key === name)))];
  const byField = { crosshair_px: [0], corners_px: [1, 2, 3] }[field] || [0, 1, 2, 3];
  state.refusal = { points: named.length ? named : byField };
}

export function clearRefusalFor(index) {
  if (state.refusal && (index === null || state.refusal.points.includes(index))) {
    $("message").hidden = true;
    state.refusal = null;
  }
}

export function handleAuth(status) {
  if (status === 401 || status === 403) {
    $("token-field").hidden = false;
    $("token").focus();
  }
}

export function setProgress(counts) {
  if (!counts) return;
  $("progress").hidden = false;
  const done = counts.labeled_by_annotator;
  $("progress-fill").style.width = `${counts.kept ? (100 * done) / counts.kept : 0}%`;
  const marked = counts.unlabelable ? ` · not labelable ${counts.unlabelable}` : "";
  $("progress-text").textContent = `you: ${done} of ${counts.kept} kept frames · all annotators: ${counts.labeled} · skipped ${counts.skipped}${marked}`;
}
