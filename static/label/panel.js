// The side panel: point list, buttons' enabled state, the prompt, messages and progress.

import { $, POINTS, state } from "./state.js";
import { draw } from "./viewer.js";

export function afterPointsChanged() {
  updatePanel();
  draw();
}

export function updatePanel() {
  const list = $("points");
  list.replaceChildren(
    ...POINTS.map((meta, i) => {
      const point = state.points[i];
      const li = document.createElement("li");
      li.className = i === state.selected ? "selected" : "";
      li.dataset.index = String(i);
      li.title = `${meta.hint} — press ${i + 1} to (re)place`;
      const coord = point.raw
        ? `${point.raw[0].toFixed(2)}, ${point.raw[1].toFixed(2)}`
        : point.view ? "converting…" : "not placed";
      li.innerHTML = `<kbd>${i + 1}</kbd><span class="name" style="color:${meta.color}">${meta.key}</span>` +
        `<span class="coord ${point.raw ? "" : "empty"}">${coord}</span><span class="swatch" style="background:${meta.color}"></span>` +
        (i === state.armed ? `<span class="hint">${meta.hint}</span>` : "");
      li.addEventListener("click", () => select(i, true));
      return li;
    }),
  );
  $("undo-btn").disabled = !state.history.length;
  $("redo-btn").disabled = !state.future.length;
  $("submit-btn").disabled = !state.frame || state.submitting || !state.points.every((p) => p.view || p.raw);
  updatePrompt();
}

export function updatePrompt() {
  const prompt = $("prompt");
  prompt.classList.remove("done");
  if (!state.runId) { prompt.textContent = "Pick a run to start labelling"; return; }
  if (!state.frame) { prompt.textContent = state.doneText || "Loading…"; return; }
  if (state.armed !== null) {
    const point = state.points[state.armed];
    const text = point.view || point.raw
      ? `${POINTS[state.armed].key} selected: click to move it (${POINTS[state.armed].hint}), or nudge with the arrow keys`
      : POINTS[state.armed].prompt;
    prompt.innerHTML = `<span class="dot" style="background:${POINTS[state.armed].color}"></span>${text}`;
    return;
  }
  prompt.classList.add("done");
  prompt.textContent = state.editing
    ? `Editing your label (version ${state.editing.version}) — adjust, then Enter replaces it`
    : "All four points placed — drag or nudge to refine, Enter to submit";
}

export function select(index, arm) {
  state.selected = index;
  if (arm) state.armed = index;
  afterPointsChanged();
}

export function showMessage(kind, text, action = null) {
  const box = $("message");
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
  $("progress-text").textContent = `you: ${done} of ${counts.kept} kept frames · all annotators: ${counts.labeled} · skipped ${counts.skipped}`;
}
