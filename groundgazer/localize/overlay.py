"""Draw a ``FrameResult`` on its raw frame: corners, the crosshair's square, laser lines, markers, pose text.

The drawn geometry (``overlay_geometry``) is computed from the frame's measurement only when
something draws: the localizer itself never projects it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.geometry import apply_homography
from groundgazer.localize.result import FrameResult
from groundgazer.rig import Rig

_SHIFT = 4  # sub-pixel drawing: coordinates in 1/16 px
_SCALE = 1 << _SHIFT

CORNER_BGR = (0, 200, 255)
SQUARE_BGR = (0, 0, 255)
CROSSHAIR_BGR = (255, 0, 255)
MARKER_BGR = (0, 255, 0)
TEXT_BGR = (255, 255, 255)


def _fixed(points: np.ndarray | list | tuple) -> np.ndarray:
    return np.round(np.asarray(points, dtype=np.float64) * _SCALE).astype(np.int32)


ARM_SAMPLES = 25  # points per drawn laser line


@dataclass(frozen=True)
class OverlayGeometry:
    """Raw pixels of what a frame's result shows: ``square_corners_px`` (4,2) the crosshair's
    square, counter-clockwise from its (i*s, j*s) corner (None without a pose in a square);
    ``arms_px``: sampled points (ARM_SAMPLES, 2) of the two fitted laser lines."""

    square_corners_px: np.ndarray | None
    arms_px: tuple[np.ndarray, ...]


def overlay_geometry(
    result: FrameResult, rig: Rig, *, arm_reach_m: float = 0.15
) -> OverlayGeometry:
    """The crosshair's square and the laser lines of ``result`` in raw pixels."""
    m, alignment = result.measurement, result.alignment
    if m is None or alignment is None or m.homography is None or m.lattice is None:
        return OverlayGeometry(None, ())
    if m.centre_lattice is None:
        return OverlayGeometry(None, ())
    s = m.lattice.square_m
    H = m.homography.H_normalized_lattice
    camera = rig.camera
    world = alignment.world_from_lattice(m.centre_lattice[None], s)[0]
    i, j = np.floor(world / s).astype(int)
    corners_world = np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], dtype=np.float64) * s
    square_px = camera.distort_normalized(
        apply_homography(H, alignment.lattice_from_world(corners_world, s))
    )
    arms: tuple[np.ndarray, ...] = ()
    if m.crosshair is not None:
        steps = np.linspace(-arm_reach_m / s, arm_reach_m / s, ARM_SAMPLES)[:, None]
        arms = tuple(
            camera.distort_normalized(apply_homography(H, m.centre_lattice + steps * arm.direction))
            for arm in (m.crosshair.arm_x, m.crosshair.arm_y)
        )
    return OverlayGeometry(square_px if np.isfinite(square_px).all() else None, arms)


def draw_overlay(image_bgr: np.ndarray, result: FrameResult, rig: Rig) -> np.ndarray:
    """A copy of ``image_bgr`` (HxWx3 uint8) with the result drawn on it (raw-pixel geometry)."""
    out = image_bgr.copy()
    geometry = overlay_geometry(result, rig)
    thickness = max(1, round(out.shape[1] / 960))
    for u, v in result.corners_px:
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(
                out, tuple(_fixed([u, v])), 5 * _SCALE, CORNER_BGR, thickness, cv2.LINE_AA, _SHIFT
            )
    if geometry.square_corners_px is not None:
        cv2.polylines(
            out,
            [_fixed(geometry.square_corners_px).reshape(-1, 1, 2)],
            True,
            SQUARE_BGR,
            thickness + 1,
            cv2.LINE_AA,
            _SHIFT,
        )
        first = geometry.square_corners_px[0]
        cv2.circle(out, tuple(_fixed(first)), 8 * _SCALE, SQUARE_BGR, -1, cv2.LINE_AA, _SHIFT)
    for arm in geometry.arms_px:
        pts = arm[np.isfinite(arm).all(axis=1)]
        if len(pts) >= 2:
            cv2.polylines(
                out,
                [_fixed(pts).reshape(-1, 1, 2)],
                False,
                CROSSHAIR_BGR,
                thickness,
                cv2.LINE_AA,
                _SHIFT,
            )
    if result.crosshair_px is not None:
        c = _fixed(result.crosshair_px)
        r = 12 * _SCALE
        cv2.line(
            out, (c[0] - r, c[1]), (c[0] + r, c[1]), CROSSHAIR_BGR, thickness, cv2.LINE_AA, _SHIFT
        )
        cv2.line(
            out, (c[0], c[1] - r), (c[0], c[1] + r), CROSSHAIR_BGR, thickness, cv2.LINE_AA, _SHIFT
        )
    elif rig.crosshair.expected_px is not None:
        c = _fixed(rig.crosshair.expected_px)
        cv2.circle(out, tuple(c), 10 * _SCALE, CROSSHAIR_BGR, thickness, cv2.LINE_AA, _SHIFT)
    for marker in result.markers:
        cv2.polylines(
            out,
            [_fixed(marker.corners_px).reshape(-1, 1, 2)],
            True,
            MARKER_BGR,
            thickness,
            cv2.LINE_AA,
            _SHIFT,
        )
        top = 0.5 * (marker.corners_px[0] + marker.corners_px[1])
        cv2.line(
            out,
            tuple(_fixed(marker.centre_px)),
            tuple(_fixed(top)),
            MARKER_BGR,
            thickness,
            cv2.LINE_AA,
            _SHIFT,
        )
        label = (
            marker.payload if marker.square is None else f"{marker.payload} {list(marker.square)}"
        )
        org = np.round(marker.corners_px.min(axis=0)).astype(int)
        _text(out, label, (int(org[0]), int(org[1]) - 6), scale=0.6)
    _text(out, _pose_text(result), (12, 32), scale=0.9)
    return out


def _pose_text(result: FrameResult) -> str:
    pose = result.pose
    if pose.x_m is None or pose.y_m is None or pose.theta_deg is None:
        return f"frame {pose.frame}  {pose.status}"
    anchored = "" if pose.anchored else " (not anchored)"
    square = "" if pose.square is None else f"  square {pose.square[0]},{pose.square[1]}"
    return (
        f"frame {pose.frame}  x {pose.x_m * 1000:.1f} mm  y {pose.y_m * 1000:.1f} mm  "
        f"theta {pose.theta_deg:.2f} deg  {pose.status}{anchored}{square}"
    )


def _text(image: np.ndarray, text: str, org: tuple[int, int], *, scale: float) -> None:
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, TEXT_BGR, 1, cv2.LINE_AA)
