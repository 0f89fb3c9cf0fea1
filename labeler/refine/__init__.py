"""Assisted sub-pixel labelling: a click refined to the feature the person meant.

- ``refine_corner``: a chessboard X-corner -> its saddle point (``labeler.refine.corner``);
- ``refine_crosshair``: the crosshair centre -> the intersection of the two laser lines
  fitted near the click (``labeler.refine.crosshair``);
- ``refine_point``: either, by name (``POINT_KIND`` maps P5, P1, P2, P3 to the kind).

Everything works in RAW-frame pixels on the frame as recorded, and is written for the
labeler alone: labels must stay an independent check of the localizer, so nothing here
comes from ``groundgazer.localize``.  "Nothing refinable here" is a ``Refinement``
with a reason, not an exception.
"""

from __future__ import annotations

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.rig import Rig
from labeler.refine.corner import CornerConfig, refine_corner
from labeler.refine.crosshair import CrosshairConfig, refine_crosshair
from labeler.refine.result import POINT_KINDS, Refinement

POINT_KIND = {"P5": "crosshair", "P1": "corner", "P2": "corner", "P3": "corner"}


def refine_point(
    image: np.ndarray,
    kind: str,
    click_px,
    *,
    camera: CameraModel | None = None,
    rig: Rig | None = None,
    search_px: float | None = None,
) -> Refinement:
    """Refine one click (raw pixels) in the raw frame ``image`` (BGR uint8): ``kind`` is
    ``crosshair`` or ``corner``; ``camera`` (or the ``rig``'s) fits lines where they are straight;
    ``search_px`` overrides how far from the click the feature may be."""
    if rig is not None:
        camera = rig.camera
    if kind == "crosshair":
        config = CrosshairConfig() if search_px is None else CrosshairConfig(search_px=search_px)
        return refine_crosshair(image, click_px, camera=camera, rig=rig, config=config)
    if kind == "corner":
        corner = CornerConfig() if search_px is None else CornerConfig(search_px=search_px)
        return refine_corner(image, click_px, camera=camera, config=corner)
    raise ValueError(f"kind: expected one of {', '.join(POINT_KINDS)}, got {kind!r}")


__all__ = [
    "POINT_KIND",
    "POINT_KINDS",
    "CornerConfig",
    "CrosshairConfig",
    "Refinement",
    "refine_corner",
    "refine_crosshair",
    "refine_point",
]
