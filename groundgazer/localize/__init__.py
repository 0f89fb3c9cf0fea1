"""The GroundGazer localizer: raw frame -> pose of the laser crosshair on the chessboard floor.

Stages (docs/localizer.md): fixed regions of the image (``regions``), coarse
lattice without a prior (``lattice``), sub-pixel corners in the raw image and
a local homography (``corners``), laser crosshair in lattice coordinates
(``crosshair``), camera vibration from the homography (``vibration``),
markers (``markers``), square identity (``identity``), the per-frame
measurement (``measure``) and the stateful ``Localizer`` (tracking,
anchoring, failures); ``overlay.draw_overlay`` draws a result.
"""

from __future__ import annotations

from groundgazer.localize.config import LocalizerConfig
from groundgazer.localize.localizer import Localizer, localize_frames
from groundgazer.localize.markers import MarkerDetection, detect_markers
from groundgazer.localize.result import FrameResult

__all__ = [
    "FrameResult",
    "Localizer",
    "LocalizerConfig",
    "MarkerDetection",
    "detect_markers",
    "localize_frames",
]
