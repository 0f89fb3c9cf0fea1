// Mouse/pen input on the canvas: click to place the armed point, drag a point, drag to pan, wheel to zoom.

import { afterPointsChanged } from "./panel.js";
import { firstUnplaced, pushHistory, setPoint, snapshot } from "./points.js";
import { state } from "./state.js";
import { canvas, draw, hitTest, toImage, viewerEl, zoomAt } from "./viewer.js";

function pointerPos(event) {
  const rect = canvas.getBoundingClientRect();
  return { x: event.clientX - rect.left, y: event.clientY - rect.top };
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
    state.points[drag.index].view = toImage(pos.x, pos.y);
    state.points[drag.index].raw = null;
    state.points[drag.index].seq += 1;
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
    if (drag.moved) setPoint(drag.index, toImage(pos.x, pos.y));
  } else if (drag.kind === "click" && !drag.moved && state.armed !== null) {
    pushHistory();
    const index = state.armed;
    setPoint(index, toImage(pos.x, pos.y));
    state.selected = index;
    state.armed = firstUnplaced();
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
  const delta = event.deltaMode === 1 ? event.deltaY * 33 : event.deltaY;
  zoomAt(pos.x, pos.y, Math.exp(-delta * 0.0015));
}, { passive: false });

canvas.addEventListener("contextmenu", (event) => event.preventDefault());
