"""Draft frames: a drive rendered at half the camera's resolution, then enlarged to full size.

The live demo needs a frame every 0.12 s from its first seconds; a full ``paper`` frame
costs ~0.4 s of CPU, most of it per pixel (every pixel's ray is cast and shaded, supersampling
only adds samples near edges), so fewer supersamples save little and a quarter of the pixels
saves three quarters.  A draft is the same drive (same config, seed and truth: only the
camera's resolution and the supersamples change) rendered through ``CameraModel.scaled(1/2)``
and enlarged with ``cv2.resize`` (bilinear): OpenCV's resize maps pixel centres exactly as
``scaled`` moves the principal point, so every floor point lands where the full camera sees
it.  What a draft loses is detail finer than two pixels (edges, noise and the laser's profile
are smoother); the localizer measures drafts of ``paper`` within about 0.3 mm and 0.1 deg of
the truth (``tests/groundgazer/test_sim_draft.py``).  Drafts are for the demo only: presets,
``simulate`` and ``bench`` always render full frames.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from groundgazer.sim.presets import SimConfig, resolved_camera

DRAFT_SCALE = 0.5  # of the camera's width and height: a quarter of the pixels
DRAFT_SUPERSAMPLING = 2  # at most this many samples per axis (a draft pixel covers 2x2)
# Smaller cameras get no drafts: a 640x400 camera's 320x200 draft is too coarse to localize
# (no pose at all in tests/server/test_sim_run.py), and its full frames cost ~1/7 of 1920x1200's.
DRAFT_MIN_CAMERA_PIXELS = 1_000_000


def worth_drafting(cfg: SimConfig) -> bool:
    """Whether ``cfg``'s camera is large enough for drafts (``DRAFT_MIN_CAMERA_PIXELS``)."""
    camera = resolved_camera(cfg)
    return camera.width * camera.height >= DRAFT_MIN_CAMERA_PIXELS


def draft_config(cfg: SimConfig) -> SimConfig:
    """``cfg`` at ``DRAFT_SCALE`` times its image size, with at most ``DRAFT_SUPERSAMPLING``."""
    camera = resolved_camera(cfg)
    size = (round(camera.width * DRAFT_SCALE), round(camera.height * DRAFT_SCALE))
    return dataclasses.replace(
        cfg,
        camera=camera,
        image_size=size,
        supersampling=min(cfg.supersampling, DRAFT_SUPERSAMPLING),
    )


def enlarged(draft: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A draft frame ``(h, w, 3)`` enlarged to ``size`` = (width, height) of the full camera."""
    return np.asarray(cv2.resize(draft, size, interpolation=cv2.INTER_LINEAR))
