"""GroundGazer: planar reference localization from a ground-facing camera.

The library never imports fastapi, sqlmodel or viser; see ``DESIGN.md``.
"""

from __future__ import annotations

__version__ = "0.1.0"
