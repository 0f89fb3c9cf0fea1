// GroundGazer labeler entry point: click the crosshair centre (P5) and three corners of its square (P1, P2, P3).
// Wires keyboard shortcuts and the panel's controls, then opens the run/frame from the URL.

import "./pointer.js";
import { TOKEN_KEY, NAME_KEY, $, state } from "./state.js";
import { afterPointsChanged, select, showMessage, updatePanel } from "./panel.js";
import { nudge, pushHistory, redo, resetPoints, undo } from "./points.js";
import { cycleView, loadRuns, nextFrame, noFrame, openFrame, reveal, selectRun, setView, submit } from "./session.js";
import { draw, fit, resizeCanvas, viewerEl, viewerSize, zoomAt } from "./viewer.js";

document.addEventListener("keydown", (event) => {
  const tag = (event.target && event.target.tagName) || "";
  if (["INPUT", "SELECT", "TEXTAREA"].includes(tag)) {
    if (event.key === "Escape") event.target.blur();
    return;
  }
  if ((tag === "BUTTON" || tag === "SUMMARY") && (event.key === "Enter" || event.key === " ")) return; // the control's own action
  const ctrl = event.ctrlKey || event.metaKey;
  const key = event.key;
  let handled = true;
  if (ctrl && (key === "z" || key === "Z")) {
    if (event.shiftKey) redo(); else undo();
  } else if (ctrl && (key === "y" || key === "Y")) {
    redo();
  } else if (ctrl) {
    handled = false;
  } else if (["1", "2", "3", "4"].includes(key)) {
    select(Number(key) - 1, true);
  } else if (key.startsWith("Arrow")) {
    const [dx, dy] = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[key];
    nudge(dx, dy, event.shiftKey);
  } else if (key === "Enter") {
    submit();
  } else if (key === "n" || key === "N") {
    nextFrame();
  } else if (key === "s" || key === "S") {
    nextFrame({ skipCurrent: true });
  } else if (key === "r" || key === "R") {
    reveal();
  } else if (key === "v" || key === "V") {
    cycleView();
  } else if (key === "f" || key === "F") {
    fit();
  } else if (key === "+" || key === "=") {
    const [cw, ch] = viewerSize();
    zoomAt(cw / 2, ch / 2, 1.5);
  } else if (key === "-") {
    const [cw, ch] = viewerSize();
    zoomAt(cw / 2, ch / 2, 1 / 1.5);
  } else if (key === "Escape") {
    state.armed = null;
    afterPointsChanged();
  } else if (key === "Delete" || key === "Backspace") {
    if (state.points[state.selected].view || state.points[state.selected].raw) {
      pushHistory();
      state.points[state.selected] = { raw: null, view: null, seq: state.points[state.selected].seq + 1 };
      state.armed = state.selected;
      afterPointsChanged();
    }
  } else {
    handled = false;
  }
  if (handled) event.preventDefault();
});

// ---------------------------------------------------------------------------------------- wiring
$("view-buttons").addEventListener("click", (event) => {
  const button = event.target.closest("button[data-view]");
  if (button) setView(button.dataset.view);
});
$("undo-btn").addEventListener("click", undo);
$("redo-btn").addEventListener("click", redo);
$("clear-btn").addEventListener("click", () => {
  pushHistory();
  const editing = state.editing;
  resetPoints();
  state.editing = editing;
  afterPointsChanged();
});
$("submit-btn").addEventListener("click", () => submit());
$("skip-btn").addEventListener("click", () => nextFrame({ skipCurrent: true }));
$("next-btn").addEventListener("click", () => nextFrame());
$("reveal-btn").addEventListener("click", reveal);
$("annotator").addEventListener("change", (event) => {
  state.annotator = event.target.value.trim();
  try { localStorage.setItem(NAME_KEY, state.annotator); } catch { /* private mode */ }
  if (state.annotator && state.runId && !state.frame) nextFrame();
});
$("token").addEventListener("change", (event) => {
  try { localStorage.setItem(TOKEN_KEY, event.target.value.trim()); } catch { /* private mode */ }
  showMessage("ok", "Token saved in this browser.");
});
$("run-select").addEventListener("change", (event) => {
  selectRun(event.target.value);
  history.replaceState(null, "", `/label?run=${state.runId}`);
  nextFrame();
});
new ResizeObserver(() => { resizeCanvas(); draw(); }).observe(viewerEl);

async function main() {
  resizeCanvas();
  const params = new URLSearchParams(location.search);
  try { state.annotator = localStorage.getItem(NAME_KEY) || ""; } catch { state.annotator = ""; }
  $("annotator").value = state.annotator;
  const runId = await loadRuns(params.get("run"));
  updatePanel();
  if (runId === null) {
    noFrame("No runs yet: start one on the dashboard.");
    return;
  }
  selectRun(runId);
  if (!state.annotator) {
    noFrame("Enter your name to start.");
    $("annotator").focus();
    return;
  }
  const frame = params.get("frame");
  if (frame !== null && String(runId) === params.get("run")) await openFrame(Number(frame));
  else await nextFrame();
}

main();
