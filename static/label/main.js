// GroundGazer labeler entry point: click the crosshair centre (P5) and three corners of its square (P1, P2, P3).
// Wires keyboard shortcuts (and the help overlay, ?), the panel's controls and the browser history, then
// opens the run/frame from the URL.

import { countInput } from "./pointer.js";
import { NAME_KEY, TOKEN_KEY, $, state } from "./state.js";
import { afterPointsChanged, clearRefusalFor, select, showMessage, updatePanel } from "./panel.js";
import { nudge, pushHistory, redo, removePoint, resetPoints, toggleUse, undo } from "./points.js";
import {
  cycleView, loadRuns, markUnlabelable, nextFrame, noFrame, openFrame, previous, reveal, selectRun, setView, submit, toggleMarkMenu,
} from "./session.js";
import { draw, fit, resizeCanvas, toggleDetail, viewerEl, zoomAnchor, zoomAt } from "./viewer.js";

function toggleHelp(open = null) {
  const help = $("help");
  help.hidden = open === null ? !help.hidden : !open;
}

function handleKey(event) {
  const tag = (event.target && event.target.tagName) || "";
  if (["INPUT", "SELECT", "TEXTAREA"].includes(tag)) {
    if (event.key === "Escape") event.target.blur();
    return false;
  }
  if ((tag === "BUTTON" || tag === "SUMMARY") && (event.key === "Enter" || event.key === " ")) return false; // the control's own action
  const ctrl = event.ctrlKey || event.metaKey;
  const key = event.key;
  if (key === "?" || (key === "/" && event.shiftKey)) { toggleHelp(); return true; }
  if (key === "Escape") {
    toggleHelp(false);
    toggleMarkMenu(false);
    state.armed = null;
    afterPointsChanged();
    return true;
  }
  if (!$("mark-menu").hidden && ["1", "2", "3", "4"].includes(key)) {
    markUnlabelable(Number(key) - 1);
    return true;
  }
  if (ctrl && (key === "z" || key === "Z")) {
    if (event.shiftKey) redo(); else undo();
  } else if (ctrl && (key === "y" || key === "Y")) {
    redo();
  } else if (ctrl) {
    return false;
  } else if (["1", "2", "3", "4"].includes(key)) {
    select(Number(key) - 1, true);
  } else if (key.startsWith("Arrow")) {
    const [dx, dy] = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[key];
    nudge(dx, dy, event.shiftKey);
  } else if (key === "Enter") {
    submit();
  } else if (key === "n" || key === "N") {
    nextFrame();
  } else if (key === "p" || key === "P") {
    previous();
  } else if (key === "s" || key === "S") {
    nextFrame({ skipCurrent: true });
  } else if (key === "u" || key === "U") {
    toggleMarkMenu();
  } else if (key === "k" || key === "K") {
    toggleUse();
  } else if (key === "r" || key === "R") {
    reveal();
  } else if (key === "v" || key === "V") {
    cycleView();
  } else if (key === "f" || key === "F") {
    fit();
  } else if (key === "z" || key === "Z") {
    toggleDetail();
  } else if (key === "+" || key === "=") {
    zoomAt(...zoomAnchor(), 2);
  } else if (key === "-" || key === "_") {
    zoomAt(...zoomAnchor(), 0.5);
  } else if (key === "Delete" || key === "Backspace") {
    removePoint(state.selected);
  } else {
    return false;
  }
  return true;
}

document.addEventListener("keydown", (event) => {
  if (handleKey(event)) {
    event.preventDefault();
    if (!["Shift", "Control", "Meta", "Alt"].includes(event.key)) countInput("keys");
  }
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
  clearRefusalFor(null);
  afterPointsChanged();
});
$("submit-btn").addEventListener("click", () => submit());
$("skip-btn").addEventListener("click", () => nextFrame({ skipCurrent: true }));
$("next-btn").addEventListener("click", () => nextFrame());
$("prev-btn").addEventListener("click", previous);
$("mark-btn").addEventListener("click", () => toggleMarkMenu());
$("mark-menu").addEventListener("click", (event) => {
  const button = event.target.closest("button[data-reason]");
  if (button) markUnlabelable(Number(button.dataset.reason));
});
$("help-btn").addEventListener("click", () => toggleHelp());
$("help").addEventListener("click", (event) => { if (event.target.id === "help" || event.target.closest(".help-close")) toggleHelp(false); });
$("reveal-btn").addEventListener("click", reveal);
$("square-input").addEventListener("input", () => clearRefusalFor(null));
$("annotator").addEventListener("change", (event) => {
  state.annotator = event.target.value.trim();
  try { localStorage.setItem(NAME_KEY, state.annotator); } catch { /* private mode */ }
  if (state.annotator && state.runId && !state.frame) nextFrame({ first: true });
});
$("token").addEventListener("change", (event) => {
  try { localStorage.setItem(TOKEN_KEY, event.target.value.trim()); } catch { /* private mode */ }
  showMessage("ok", "Token saved in this browser.");
});
$("run-select").addEventListener("change", (event) => {
  selectRun(event.target.value);
  nextFrame({ first: true });
});
// Back / Forward move between the frames of this session and stay in the labeler
window.addEventListener("popstate", (event) => {
  const entry = event.state;
  if (!entry || entry.frame === undefined || String(entry.run) !== String(state.runId)) return;
  openFrame(entry.frame, { how: "history", index: entry.index });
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
  if (frame !== null && String(runId) === params.get("run")) await openFrame(Number(frame), { how: "first" });
  else await nextFrame({ first: true });
}

main();
