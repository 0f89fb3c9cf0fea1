"""Marker texture in the lattice window, masked from the lattice and corner stages.

A marker is not a chessboard: its modules add edges at their own pitch, in
their own directions (markers are laid by hand, a few degrees off), which pull
the lattice's angle and phase; and a chessboard corner next to a marker is no
X-corner any more where a quadrant test point or the cornerSubPix window lands
on its modules or on the white sheet it is printed on.  The paper masks its QR
codes; here they are found before anything is known about the frame, by what
a marker is made of: **ink**, dark in the blue channel, where both floor
colours are bright (blue squares are dark only in red), and grey (not blue-ish:
a blue square in the robot's shadow is darker in blue too, but stays far
bluer than red).  The local maximum of blue normalises light falling off and
vignetting.  The
ink, grown by the quiet zone and a margin, is the marker's sheet; the lattice
ignores its gradients and no corner within reach of it is used.  Dark
objects on the floor (shoes, cables) are masked the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.cvcompat import points2
from groundgazer.localize.regions import FloorWindow

INK_FRACTION = 0.45  # blue below this fraction of the local maximum: ink (blue squares ~0.75)
LOCAL_MAX_M = 0.025  # the white paper around a module (shadow, glare and vignetting are smoother)
MIN_INK_PX = 6  # fewer ink pixels than this: noise, no mask
INK_BLUE_RED = 2.0  # ink and dark objects are grey (blue ~ red); blue squares have blue ~ 4 red


@dataclass(frozen=True)
class MarkerMask:
    """``sheet`` (rows, cols) bool: window pixels on a marker or its quiet zone (grown ink);
    ``clearance_px`` (rows, cols) float32: distance of each pixel to the nearest sheet pixel;
    ``window``: the window they are pixels of."""

    sheet: np.ndarray
    clearance_px: np.ndarray
    window: FloorWindow

    def outlines_robot_m(self) -> list[np.ndarray]:
        """The sheets' outlines, ``(N,2)`` robot metres each (for drawing)."""
        contours, _ = cv2.findContours(
            self.sheet.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        return [self.window.robot_from_window(points2(c)) for c in contours]

    def gradient_weights(self, base: np.ndarray | None) -> np.ndarray:
        """``base`` (or 1) with the sheet zeroed, float32 (the lattice's gradient mask)."""
        keep = (~self.sheet).astype(np.float32)
        return keep if base is None else base * keep

    def clear(self, points_px: np.ndarray, radius_px: float) -> np.ndarray:
        """``(N,)`` bool: window points ``(N,2)`` (c, r) at least ``radius_px`` from any sheet pixel
        (points outside the window count as clear)."""
        pts = np.round(np.asarray(points_px, dtype=np.float64).reshape(-1, 2)).astype(np.int64)
        rows, cols = self.sheet.shape
        inside = (pts[:, 0] >= 0) & (pts[:, 0] < cols) & (pts[:, 1] >= 0) & (pts[:, 1] < rows)
        out = np.ones(len(pts), dtype=bool)
        out[inside] = self.clearance_px[pts[inside, 1], pts[inside, 0]] >= radius_px
        return out


def ink_pixels(bgr: np.ndarray, *, local_max_px: int) -> np.ndarray:
    """``(rows, cols)`` bool: marker ink (or a dark object) in a BGR uint8 view of the floor, the
    local maximum of blue taken over ``local_max_px`` (about ``LOCAL_MAX_M`` of floor)."""
    blue = np.ascontiguousarray(bgr[..., 0])
    k = max(3, int(local_max_px) | 1)
    local_max = cv2.dilate(blue, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    b = blue.astype(np.float32)
    red = bgr[..., 2].astype(np.float32)
    # dark in blue (both floor colours are bright there) and not blue-ish: a blue square in the
    # robot's shadow is dark-ish in blue too, but stays four times brighter in blue than in red
    return (b < INK_FRACTION * local_max.astype(np.float32)) & (b < INK_BLUE_RED * red + 8.0)


def marker_mask(
    window_bgr: np.ndarray, window: FloorWindow, *, m_per_px: float, grow_m: float
) -> MarkerMask | None:
    """The marker sheets of ``window``'s view (BGR uint8, sampled at ``m_per_px``), or None when
    it shows no ink.  ``grow_m``: how far a sheet reaches beyond its ink (quiet zone and paper
    margin)."""
    ink = ink_pixels(window_bgr, local_max_px=int(round(LOCAL_MAX_M / m_per_px))) & window.valid
    if int(ink.sum()) < MIN_INK_PX:
        return None
    r = max(1, int(np.ceil(grow_m / m_per_px)))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    sheet = cv2.dilate(ink.astype(np.uint8), disk).astype(bool)
    clearance = cv2.distanceTransform((~sheet).astype(np.uint8), cv2.DIST_L2, 3)
    return MarkerMask(sheet, clearance, window)
