"""Draft frames (``groundgazer.sim.draft``): the demo's first lap, half the resolution, enlarged.

A draft must be the same drive (the same truth) and a frame the localizer measures as
accurately as the demo shows it: within a fraction of a millimetre of the truth.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from groundgazer.geometry import wrap_deg
from groundgazer.localize import Localizer
from groundgazer.poses import PoseStatus
from groundgazer.sim import Simulator, preset
from groundgazer.sim.draft import draft_config, enlarged

FRAMES = 6
SEED = 0  # the demo's drive


@lru_cache(maxsize=1)
def drives() -> tuple[Simulator, Simulator]:
    full = Simulator(preset("paper"), seed=SEED, frames=240)
    return full, Simulator(draft_config(full.cfg), seed=SEED, frames=240)


def cached_draft(draft: Simulator, k: int, size: tuple[int, int]) -> np.ndarray:
    """Frame ``k`` as the demo plays it: the draft through the cache's q95 JPEG, enlarged."""
    ok, data = cv2.imencode(".jpg", draft.render(k), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return enlarged(cv2.imdecode(data, cv2.IMREAD_COLOR), size)


def test_a_draft_is_the_same_drive_at_half_the_resolution() -> None:
    full, draft = drives()
    assert draft.camera.size == (960, 600) and draft.cfg.supersampling == 2
    assert full.cfg.supersampling == 3 and full.camera.size == (
        1920,
        1200,
    )  # the preset is unchanged
    for k in (0, 57, 239):
        assert draft.truth(k) == full.truth(k)
        full_truth, draft_truth = full.render_truth(k), draft.render_truth(k)
        np.testing.assert_array_equal(draft_truth.T_world_camera, full_truth.T_world_camera)
        # pixel centres: u_full = 2 u_draft + 0.5, the mapping cv2.resize enlarges by
        np.testing.assert_allclose(
            2 * draft_truth.crosshair_px + 0.5, full_truth.crosshair_px, atol=1e-6
        )


def test_the_localizer_measures_enlarged_drafts_within_a_fraction_of_a_millimetre() -> None:
    full, draft = drives()
    localizer = Localizer(full.rig, full.floor)
    errors_mm, errors_deg = [], []
    for k in range(FRAMES):
        image = cached_draft(draft, k, full.camera.size)
        assert image.shape == (1200, 1920, 3)
        pose = localizer.process(image, t=k / full.fps, frame=k).pose
        truth = full.truth(k)
        assert pose.status in (PoseStatus.MEASURED, PoseStatus.TRACKED), pose.status
        assert pose.square == truth.square
        errors_mm.append(((pose.x_m - truth.x_m) * 1000, (pose.y_m - truth.y_m) * 1000))
        errors_deg.append(wrap_deg(pose.theta_deg - truth.theta_deg))
    errors = np.abs(np.array(errors_mm))
    # seed 0, frames 0-5: MAE 0.11 mm (x), 0.07 mm (y), max 0.18 mm, 0.044 deg; the paper's bar is 0.92 mm
    assert errors.mean(axis=0).max() < 0.2, errors
    assert errors.max() < 0.4, errors
    assert np.abs(errors_deg).max() < 0.15, errors_deg
