// Labeler constants and the one shared, mutable page state (every module reads and writes it).
//
// Coordinates: image pixels follow OpenCV (the centre of the top-left pixel is (0, 0)); the raster
// pixel i covers [i - 0.5, i + 0.5].  On screen: x = tx + (u + 0.5) * scale.  Clicks are kept in the
// shown view's pixels for drawing and in RAW-frame pixels (converted by the server, exact) for
// storage, whatever view was shown.  Each click is refined by the server (an X-corner's saddle, the
// laser lines' crossing); a point uses its refined position unless the person keeps the click (K).
// Blind mode: the estimate is never shown before submitting.

export const POINTS = [
  { key: "P5", color: "#22c55e", prompt: "Click the crosshair centre (P5)", hint: "crosshair centre" },
  { key: "P1", color: "#f59e0b", prompt: "Click a corner of its square (P1)", hint: "a corner of the crosshair's square" },
  { key: "P2", color: "#ef4444", prompt: "Click the next corner along the x-direction line (P2)", hint: "next corner along the x-direction line" },
  { key: "P3", color: "#38bdf8", prompt: "Click the next corner along the other edge (P3)", hint: "next corner along the other edge" },
];
export const VIEWS = ["raw", "undistorted", "topdown"];
export const VIEW_NAMES = { raw: "raw", undistorted: "undistorted", topdown: "top-down" };
export const UNLABELABLE = [
  { reason: "laser_invisible", text: "laser invisible" },
  { reason: "blurred", text: "blurred" },
  { reason: "occluded", text: "occluded" },
  { reason: "other", text: "other" },
];
export const MAX_SCALE = 64; // screen px per image px
export const HIGH_ZOOM = 4; // from here on arrows nudge by 0.1 px
export const DETAIL_ZOOM = 8; // Z jumps between the frame's overview and this zoom (or the last one chosen)
export const WHEEL_NOTCH = 100; // deltaY of one wheel notch; one notch doubles or halves the zoom
export const LOUPE_SCALE = 12; // the loupe's fixed magnification: screen px per image px
export const HIT_RADIUS = 10; // screen px
export { TOKEN_KEY } from "../js/api.js"; // shared with the dashboard
export const NAME_KEY = "groundgazer.annotator";

export const $ = (id) => document.getElementById(id);

export function newPoint() {
  // raw/view: the click; refined: {raw, view, shift, sigma} from the server; use: which the label takes
  return { raw: null, view: null, refined: null, refineError: null, refining: false, use: "refined", zoom: null, placedView: null, seq: 0 };
}

export const state = {
  runId: null,
  annotator: "",
  frame: null, // {frame, t, image_url, views, focus, labels, counts?}
  view: "raw",
  image: null,
  imageSize: [0, 0],
  scale: 1,
  tx: 0,
  ty: 0,
  points: POINTS.map(newPoint),
  selected: 0,
  armed: 0, // index the next click places, or null
  history: [],
  future: [],
  skip: new Set(),
  visited: [], // frames shown in this session, as the browser history has them (P / Back go back)
  visitIndex: -1, // where the frame on screen is in ``visited``
  editing: null, // {id, version} of this annotator's label on the frame
  lastResult: null,
  revealed: false,
  pending: new Set(),
  cursor: null, // {x, y} screen px inside the viewer
  drag: null,
  lastNudge: { at: 0, index: -1 },
  loadToken: 0,
  shownFrame: null, // the frame whose image is on screen
  viewToken: 0,
  submitting: false,
  shownView: null, // the view of the image on screen (state.view may be on its way)
  detailZoom: DETAIL_ZOOM,
  refusal: null, // {points: [indices]}: the message on screen is about these points
  inputs: null, // inputs on the frame on screen: {clicks, keys, wheel, drags}
};

// Measured in the page, read by the browser test: ms from asking for the next frame to its first draw,
// and the inputs (clicks, keys, wheel notches, drags) each submitted frame took.
window.labelerStats = { nextFrameMs: [], submitMs: [], drawMs: [], inputsPerFrame: [] };
// Read-only view of the viewer for tests and debugging: where image pixels are on the canvas.
window.labeler = {
  transform: () => ({ scale: state.scale, tx: state.tx, ty: state.ty, view: state.shownView, frame: state.shownFrame }),
  rawPoints: () => state.points.map((p) => p.raw),
  points: () => state.points.map((p) => ({ raw: p.raw, refined: p.refined && p.refined.raw, use: p.use, zoom: p.zoom, error: p.refineError })),
  busy: () => state.pending.size > 0,
};
