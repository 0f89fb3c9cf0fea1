// Mouse/pen input on the canvas: click to place the armed point, drag a point, drag to pan, wheel to zoom.
// Every input on a frame is counted (state.inputs), so the page can say what a label cost.

import { afterPointsChanged } from "./panel.js";
import { firstUnplaced, pushHistory, setPoint, snapshot } from "./points.js";
import { WHEEL_NOTCH, state } from "./state.js";
import { canvas, draw, hitTest, toImage, viewerEl, zoomAt } from "./viewer.js";

function pointerPos(event) {
  const rect = canvas.getBoundingClientRect();
  return { x: event.clientX - rect.left, y: event.clientY - rect.top };
}

export function countInput(kind, amount = 1) {
  if (state.inputs) state.inputs[kind] = (state.inputs[kind] || 0) + amount;
}

canvas.addEventListener("pointerdown", (event) => {
  if (!state.image) return;
  viewerEl.focus({ preventScroll: true });
  const pos = pointerPos(event);
  canvas.setPointerCapture(event.pointerId);
  const hit = event.button === 0 ? hitTest(pos.x, pos.y) : null;
  if (hit !== null) {
    state.selected = hit;
    state.drag = { kind: "point", index: hit, start: pos, before: snapshot(), moved: false };
  } else {
    state.drag = { kind: event.button === 0 ? "click" : "pan", start: pos, last: pos, moved: false };
  }
  draw();
});

canvas.addEventListener("pointermove", (event) => {
  const pos = pointerPos(event);
  state.cursor = pos;
  const drag = state.drag;
  if (drag && drag.kind === "point") {
    if (!drag.moved) {
      if (Math.hypot(pos.x - drag.start.x, pos.y - drag.start.y) < 2) return;
      drag.moved = true;
      state.history.push(drag.before); // one undo step per drag
      state.future = [];
    }
    const point = state.points[drag.index];
    point.view = toImage(pos.x, pos.y); // the click follows the pointer; refined on release
    point.refined = null;
    point.use = "refined";
  } else if (drag && (drag.kind === "click" || drag.kind === "pan")) {
    if (Math.hypot(pos.x - drag.start.x, pos.y - drag.start.y) > 4) drag.moved = true;
    if (drag.moved || drag.kind === "pan") {
      state.tx += pos.x - drag.last.x;
      state.ty += pos.y - drag.last.y;
      viewerEl.classList.add("panning");
    }
    drag.last = pos;
  }
  viewerEl.classList.toggle("over-point", !drag && hitTest(pos.x, pos.y) !== null);
  draw();
});

canvas.addEventListener("pointerup", (event) => {
  const drag = state.drag;
  state.drag = null;
  viewerEl.classList.remove("panning");
  if (!drag) return;
  const pos = pointerPos(event);
  if (drag.kind === "point") {
    if (drag.moved) {
      countInput("drags");
      setPoint(drag.index, toImage(pos.x, pos.y));
    } else {
      countInput("clicks"); // selected the point
    }
  } else if (drag.kind === "click" && !drag.moved && state.armed !== null) {
    countInput("clicks");
    pushHistory();
    const index = state.armed;
    setPoint(index, toImage(pos.x, pos.y));
    state.selected = index;
    state.armed = firstUnplaced();
  } else if (drag.moved) {
    countInput("drags"); // a pan
  } else {
    countInput("clicks");
  }
  afterPointsChanged();
});

canvas.addEventListener("pointerleave", () => {
  state.cursor = null;
  draw();
});

canvas.addEventListener("wheel", (event) => {
  if (!state.image) return;
  event.preventDefault();
  const pos = pointerPos(event);
  state.cursor = pos;
  const delta = event.deltaMode === 1 ? event.deltaY * 33 : event.deltaY;
  // one notch (100) doubles or halves the zoom: the whole frame to 16x in 5 notches
  const clamped = Math.max(-3 * WHEEL_NOTCH, Math.min(3 * WHEEL_NOTCH, delta));
  countInput("wheel", Math.abs(clamped) / WHEEL_NOTCH);
  zoomAt(pos.x, pos.y, 2 ** (-clamped / WHEEL_NOTCH));
}, { passive: false });

canvas.addEventListener("contextmenu", (event) => event.preventDefault());
