"""The check view: one image that shows at a glance why a frame localizes or fails.

Four panels (each ``panel_size`` px, 2 x 2):

- raw frame with the localizer's overlay (``groundgazer.localize.overlay``)
  and the crosshair search circle of the rig,
- undistorted view (a pinhole view of the same camera) with the found
  corners, the crosshair's square, the crosshair and the markers,
- top-down view (robot frame, forward up) through the rig's nominal
  calibration, with the same marks and the robot axes through the expected
  crosshair, so a wrong top-down calibration shows as a skewed square,
- text: pose and status, what was found, what is missing, timings.

``CheckRenderer(rig)`` precomputes the remap tables once and can be reused
(the server renders many frames); ``render_check`` keeps one per rig.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import cv2
import numpy as np

from groundgazer.geometry import apply_homography
from groundgazer.localize.overlay import draw_overlay, overlay_geometry
from groundgazer.poses import PoseReason
from groundgazer.rig import Rig
from groundgazer.views import ViewMap

log = logging.getLogger(__name__)

PANEL_SIZE = (960, 600)
BACKGROUND = (32, 32, 32)
CORNER_COLOR = (0, 200, 255)  # BGR orange-yellow
SQUARE_COLOR = (255, 0, 255)
CROSSHAIR_COLOR = (0, 0, 255)
MARKER_COLOR = (0, 255, 0)
MASK_COLOR = (160, 160, 255)  # BGR pink: marker sheets masked from the lattice and corners
AXIS_COLORS = ((0, 255, 255), (255, 255, 0))  # robot x (forward) yellow, y (left) cyan
TEXT_COLOR = (235, 235, 235)
WARN_COLOR = (80, 170, 255)


class CheckRenderer:
    """Composes the check image for frames of one rig (remap tables computed on first use)."""

    def __init__(self, rig: Rig, *, panel_size: tuple[int, int] = PANEL_SIZE):
        self.rig = rig
        self.panel_size = panel_size
        self.undistorted = ViewMap("undistorted", rig)
        self.topdown = ViewMap("topdown", rig) if rig.topdown is not None else None

    def render(self, image: np.ndarray, result=None) -> np.ndarray:
        """The check image, uint8 BGR ``(2 * panel_h, 2 * panel_w, 3)``.

        ``image``: the raw frame (BGR or gray); ``result``: the localizer's
        ``FrameResult`` for it, or None when the localizer could not run (the
        text panel says why).
        """
        frame = _bgr(image)
        if (frame.shape[1], frame.shape[0]) != self.rig.camera.size:
            raise ValueError(
                f"image is {frame.shape[1]}x{frame.shape[0]} px but the rig's camera is "
                f"{self.rig.camera.width}x{self.rig.camera.height}"
            )
        panels = [
            self._raw_panel(frame, result),
            self._view_panel(self.undistorted, frame, result, "undistorted"),
            self._topdown_panel(frame, result),
            self._text_panel(result),
        ]
        top = np.hstack(panels[:2])
        bottom = np.hstack(panels[2:])
        return np.vstack([top, bottom])

    # ------------------------------------------------------------------ panels
    def _raw_panel(self, frame: np.ndarray, result) -> np.ndarray:
        drawn = frame.copy()
        if result is not None:
            drawn = _localizer_overlay(drawn, result, self.rig, shrink=self._shrink(drawn))
        crosshair = self.rig.crosshair
        if crosshair.expected_px is not None:
            centre = _int_point(crosshair.expected_px)
            cv2.circle(
                drawn, centre, int(crosshair.search_radius_px), (200, 200, 200), 1, cv2.LINE_AA
            )
        return self._fit(drawn, "raw frame + overlay")

    def _view_panel(self, view: ViewMap, frame: np.ndarray, result, title: str) -> np.ndarray:
        warped = view.render(frame).copy()
        if result is not None:
            _draw_marks(warped, result, self.rig, view.from_raw, shrink=self._shrink(warped))
        return self._fit(warped, title)

    def _topdown_panel(self, frame: np.ndarray, result) -> np.ndarray:
        if self.topdown is None:
            panel = np.full((self.panel_size[1], self.panel_size[0], 3), BACKGROUND, np.uint8)
            _put_lines(
                panel,
                [
                    "top-down view: the rig has no topdown section",
                    "run 'groundgazer calibrate topdown' first",
                ],
                color=WARN_COLOR,
                origin=(20, 60),
            )
            return panel
        warped = self.topdown.render(frame).copy()
        topdown = self.rig.require_topdown()
        # robot axes through the robot origin (the expected crosshair centre): 8 cm forward and left
        origin, forward, left = apply_homography(
            topdown.H_topdown_robot, np.array([[0.0, 0.0], [0.08, 0.0], [0.0, 0.08]])
        )
        for end, color in zip((forward, left), AXIS_COLORS, strict=True):
            cv2.arrowedLine(
                warped, _int_point(origin), _int_point(end), color, 2, cv2.LINE_AA, tipLength=0.15
            )
        if result is not None:
            _draw_marks(
                warped, result, self.rig, self.topdown.from_raw, shrink=self._shrink(warped)
            )
        return self._fit(
            warped, "top-down (robot frame, forward up; yellow = forward, cyan = left)"
        )

    def _text_panel(self, result) -> np.ndarray:
        panel = np.full((self.panel_size[1], self.panel_size[0], 3), BACKGROUND, np.uint8)
        lines, problems = describe(result, self.rig)
        y = _put_lines(panel, lines, color=TEXT_COLOR, origin=(20, 40))
        _put_lines(panel, problems, color=WARN_COLOR, origin=(20, y + 20))
        return panel

    def _shrink(self, image: np.ndarray) -> float:
        """How much ``_fit`` will scale ``image`` down (>= 1 means smaller on screen)."""
        return max(image.shape[1] / self.panel_size[0], image.shape[0] / self.panel_size[1])

    def _fit(self, image: np.ndarray, title: str) -> np.ndarray:
        """Scale ``image`` to fit the panel (aspect kept), centre it, print the title."""
        width, height = self.panel_size
        scale = min(width / image.shape[1], height / image.shape[0])
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        resized = cv2.resize(
            image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        )
        panel = np.full((height, width, 3), BACKGROUND, np.uint8)
        x0, y0 = (width - size[0]) // 2, (height - size[1]) // 2
        panel[y0 : y0 + size[1], x0 : x0 + size[0]] = resized
        cv2.rectangle(panel, (0, 0), (width - 1, 24), BACKGROUND, -1)
        cv2.putText(
            panel, title, (8, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT_COLOR, 1, cv2.LINE_AA
        )
        return panel


_RENDERERS: dict[int, tuple[Rig, CheckRenderer]] = {}


def render_check(image: np.ndarray, result, rig: Rig) -> np.ndarray:
    """The check image for one frame (see ``CheckRenderer.render``); remap tables are kept per rig."""
    cached = _RENDERERS.get(id(rig))
    if cached is None or cached[0] is not rig:
        if len(_RENDERERS) >= 4:
            _RENDERERS.pop(next(iter(_RENDERERS)))
        cached = (rig, CheckRenderer(rig))
        _RENDERERS[id(rig)] = cached
    return cached[1].render(image, result)


def describe(result, rig: Rig) -> tuple[list[str], list[str]]:
    """The text panel: (facts, problems), each a list of lines.  Problems say why a frame fails."""
    problems: list[str] = []
    if result is None:
        return ["no localizer result"], [
            "the localizer did not run on this frame (see the message above)"
        ]
    pose = result.pose
    reason = f"   reason: {pose.reason}" if pose.reason else ""
    lines = [
        f"frame {pose.frame}   status: {pose.status}   anchored: {'yes' if pose.anchored else 'no'}"
        + reason
    ]
    if pose.has_pose:
        lines.append(
            f"x {pose.x_m * 1000:9.2f} mm   y {pose.y_m * 1000:9.2f} mm   theta {pose.theta_deg:8.3f} deg"
        )
        if pose.sigma_x_mm is not None and pose.sigma_y_mm is not None:
            lines.append(
                f"one sigma: x {pose.sigma_x_mm:.3f} mm   y {pose.sigma_y_mm:.3f} mm   "
                f"theta {pose.sigma_theta_deg or 0.0:.4f} deg"
            )
        if pose.square is not None:
            lines.append(f"crosshair square [{pose.square[0]}, {pose.square[1]}]")
    else:
        problems.append(f"no pose: {pose.status}")
    lines.append(
        f"corners used: {len(result.corners_px)}"
        + (f"   fit residual {result.residual_px:.3f} px" if result.residual_px is not None else "")
    )
    if result.crosshair_px is not None:
        source = result.crosshair_source
        lines.append(
            f"crosshair at ({result.crosshair_px[0]:.1f}, {result.crosshair_px[1]:.1f}) px"
            + (f"  [{source}]" if source else "")
        )
    mask = result.measurement.marker_mask if result.measurement is not None else None
    if mask is not None:
        lines.append(
            f"marker sheets masked from the lattice: {len(mask.outlines_robot_m())} (pink outlines)"
        )
    lines.append(f"markers decoded: {len(result.markers)}")
    for marker in result.markers[:6]:
        where = (
            f"square [{marker.square[0]}, {marker.square[1]}]"
            if marker.square is not None
            else "not in the floor map"
        )
        lines.append(f"  {marker.kind} {marker.payload!r} -> {where}")
    if result.timings_ms:
        timings = ", ".join(f"{k} {v:.1f}" for k, v in result.timings_ms.items())
        lines += _wrap(f"timings ms: {timings}", 90)
    # Why a frame fails, in the order a person should check.
    if pose.reason:
        problems.append(f"{pose.reason}: {REASON_HELP[pose.reason]}")
    if pose.reason in (PoseReason.NO_FLOOR, PoseReason.NO_LATTICE, PoseReason.MARKER_ONLY):
        pass  # said above
    elif len(result.corners_px) == 0:
        problems.append(
            "no chessboard corners: is the floor in view, in focus, lit? is the rig's topdown right?"
        )
    elif len(result.corners_px) < 6:
        problems.append(
            f"only {len(result.corners_px)} corners: occlusion or blur near the crosshair?"
        )
    if result.crosshair_px is None:
        if rig.crosshair.mode == "laser" and pose.reason != PoseReason.NO_LASER:
            problems.append(
                "no laser crosshair found near crosshair.expected_px (laser off? too dim? outside the search circle?)"
            )
    elif rig.crosshair.expected_px is not None:
        offset = float(np.hypot(*(result.crosshair_px - np.asarray(rig.crosshair.expected_px))))
        if offset > 0.8 * rig.crosshair.search_radius_px:
            problems.append(
                f"crosshair {offset:.0f} px from expected_px: near the edge of the search circle"
            )
    unknown = [m.payload for m in result.markers if m.square is None]
    if unknown:
        problems.append(
            f"decoded markers not in the floor map: {', '.join(unknown)} (wrong floor.yaml?)"
        )
    if not pose.anchored and pose.reason not in (PoseReason.AMBIGUOUS, PoseReason.INCONSISTENT):
        problems.append("not anchored: no marker seen yet, position is relative to the start")
    return lines, problems


# What each pose reason means for the person at the check view, and what to look at.
REASON_HELP = {
    PoseReason.NO_FLOOR: "no chessboard in view: is the floor in view, in focus, lit? "
    "is the rig's topdown right?",
    PoseReason.NO_LATTICE: "a chessboard, but too few clean corners for the local fit: "
    "occlusion, blur, glare or markers all around the crosshair?",
    PoseReason.NO_LASER: "no laser crosshair near crosshair.expected_px "
    "(laser off? too dim? outside the search circle?)",
    PoseReason.MARKER_ONLY: "a marker was read, but the chessboard around the crosshair could "
    "not be measured (occlusion, blur, glare?)",
    PoseReason.AMBIGUOUS: "measured, but relative to this frame: the motion since the last pose "
    "allows several squares and no marker was in view (a gap of frames?)",
    PoseReason.INCONSISTENT: "measured, but relative to this frame: no square fits the robot's "
    "motion (rig.yaml motion limits too tight? wrong time stamps?)",
}


# ------------------------------------------------------------------ drawing helpers
def _localizer_overlay(frame: np.ndarray, result, rig: Rig, *, shrink: float) -> np.ndarray:
    return draw_overlay(frame, result, rig)


def _draw_marks(
    image: np.ndarray,
    result,
    rig: Rig,
    to_view: Callable[[np.ndarray], np.ndarray],
    *,
    shrink: float = 1.0,
) -> None:
    """Corners, the crosshair square, laser arms, crosshair and markers mapped from raw pixels into a view.

    ``shrink``: the factor the image will be scaled down by for display; marks get bigger to survive it.
    """
    k = max(1.0, shrink)
    thin, thick = max(1, round(k)), max(2, round(2 * k))
    for point in to_view(result.corners_px) if len(result.corners_px) else ():
        if np.all(np.isfinite(point)):
            cv2.circle(image, _int_point(point), round(5 * k), CORNER_COLOR, thick, cv2.LINE_AA)
    geometry = overlay_geometry(result, rig)
    mask = result.measurement.marker_mask if result.measurement is not None else None
    if mask is not None:  # marker sheets the lattice and corner stages left out
        for outline in mask.outlines_robot_m():
            in_view = to_view(rig.pixels_from_robot(outline))
            sheet = np.round(in_view[np.all(np.isfinite(in_view), axis=1)]).astype(np.int32)
            if len(sheet) >= 3:
                cv2.polylines(image, [sheet], True, MASK_COLOR, thin, cv2.LINE_AA)
    if geometry.square_corners_px is not None:
        polygon = _dense_polygon(geometry.square_corners_px, to_view)
        if polygon is not None:
            cv2.polylines(image, [polygon], True, SQUARE_COLOR, thick, cv2.LINE_AA)
    for arm in geometry.arms_px:
        points = to_view(np.asarray(arm, dtype=np.float64).reshape(-1, 2))
        points = np.round(points[np.all(np.isfinite(points), axis=1)]).astype(np.int32)
        if len(points) >= 2:
            cv2.polylines(image, [points], False, CROSSHAIR_COLOR, thin, cv2.LINE_AA)
    if result.crosshair_px is not None:
        centre = to_view(result.crosshair_px.reshape(1, 2))[0]
        if np.all(np.isfinite(centre)):
            size = round(24 * k)
            cv2.drawMarker(
                image,
                _int_point(centre),
                CROSSHAIR_COLOR,
                cv2.MARKER_CROSS,
                size,
                thick,
                cv2.LINE_AA,
            )
    for marker in result.markers:
        polygon = _dense_polygon(marker.corners_px, to_view)
        if polygon is None:
            continue
        cv2.polylines(image, [polygon], True, MARKER_COLOR, thick, cv2.LINE_AA)
        top_left = (int(polygon[0][0]), int(polygon[0][1]))
        cv2.circle(
            image, top_left, round(6 * k), MARKER_COLOR, -1, cv2.LINE_AA
        )  # the marker's top-left corner
        origin = (top_left[0] + round(8 * k), top_left[1] - round(8 * k))
        font = cv2.FONT_HERSHEY_SIMPLEX
        cv2.putText(image, marker.payload, origin, font, 0.6 * k, MARKER_COLOR, thick, cv2.LINE_AA)


def _dense_polygon(
    corners_px: np.ndarray, to_view: Callable[[np.ndarray], np.ndarray], samples: int = 12
) -> np.ndarray | None:
    """A raw-pixel quadrilateral sampled along its edges and mapped into a view (edges may curve there)."""
    corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    t = np.linspace(0.0, 1.0, samples, endpoint=False)[:, None]
    points = np.vstack([corners[k] + t * (corners[(k + 1) % 4] - corners[k]) for k in range(4)])
    mapped = to_view(points)
    if not np.all(np.isfinite(mapped)):
        return None
    return np.round(mapped).astype(np.int32)


def _put_lines(
    panel: np.ndarray, lines: list[str], *, color: tuple[int, int, int], origin: tuple[int, int]
) -> int:
    x, y = origin
    for line in lines:
        cv2.putText(panel, line, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, color, 1, cv2.LINE_AA)
        y += 26
    return y


def _wrap(text: str, width: int) -> list[str]:
    words, lines, current = text.split(" "), [], ""
    for word in words:
        if current and len(current) + 1 + len(word) > width:
            lines.append(current)
            current = "    " + word
        else:
            current = f"{current} {word}" if current else word
    return lines + ([current] if current else [])


def _int_point(point) -> tuple[int, int]:
    return int(round(float(point[0]))), int(round(float(point[1])))


def _bgr(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image: expected uint8 BGR or gray, got {image.dtype} {image.shape}")
    return image
