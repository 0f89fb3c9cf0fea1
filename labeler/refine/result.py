"""What a refinement returns: the refined pixel, how far it moved, and how sure it is.

"Nothing refinable here" is a result (``refined_px`` None and a ``reason`` the
person can act on), not an exception: the labeler then keeps the raw click.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POINT_KINDS = ("crosshair", "corner")


@dataclass(frozen=True)
class Refinement:
    """One click refined to the feature the person meant, in RAW-frame pixels (OpenCV convention).

    ``click_px`` (2,): where the person clicked.  ``refined_px`` (2,) or None:
    the X-corner's saddle point or the laser lines' intersection.
    ``covariance_px2`` (2, 2): the refined point's covariance from the fit's
    residuals (px^2).  ``residual_px``: RMS residual of the fit (px; for a
    corner, the gradient-orthogonality residual divided by the mean gradient,
    for the crosshair, the line centres' distance from the fitted lines).
    ``reason``: why there is no refined point (None when there is one).
    ``details``: numbers worth showing (support, contrast, line angles).
    """

    kind: str
    click_px: np.ndarray
    refined_px: np.ndarray | None
    covariance_px2: np.ndarray | None
    residual_px: float | None
    reason: str | None = None
    details: dict | None = None

    def __post_init__(self) -> None:
        if self.kind not in POINT_KINDS:
            raise ValueError(f"Refinement.kind: expected one of {POINT_KINDS}, got {self.kind!r}")
        click = np.asarray(self.click_px, dtype=np.float64)
        if click.shape != (2,):
            raise ValueError(f"Refinement.click_px: expected shape (2,), got {click.shape}")
        object.__setattr__(self, "click_px", click)
        if (self.refined_px is None) != (self.reason is not None):
            raise ValueError("Refinement: give either refined_px or reason, not both or neither")
        if self.refined_px is not None:
            refined = np.asarray(self.refined_px, dtype=np.float64)
            cov = np.asarray(self.covariance_px2, dtype=np.float64)
            if refined.shape != (2,) or cov.shape != (2, 2):
                raise ValueError(
                    f"Refinement: expected refined_px (2,) and covariance_px2 (2, 2), got {refined.shape}, {cov.shape}"
                )
            object.__setattr__(self, "refined_px", refined)
            object.__setattr__(self, "covariance_px2", cov)

    @property
    def ok(self) -> bool:
        return self.refined_px is not None

    @property
    def shift_px(self) -> float | None:
        """Distance from the click to the refined point (px)."""
        return (
            None if self.refined_px is None else float(np.hypot(*(self.refined_px - self.click_px)))
        )

    @property
    def sigma_px(self) -> float | None:
        """One-sigma radius of the refined point: sqrt(trace(covariance) / 2) (px)."""
        if self.covariance_px2 is None:
            return None
        return float(np.sqrt(max(np.trace(self.covariance_px2), 0.0) / 2.0))

    def to_json(self) -> dict:
        refined = self.refined_px
        return {
            "point": self.kind,
            "click_px": [float(v) for v in self.click_px],
            "refined_px": None if refined is None else [float(v) for v in refined],
            "shift_px": None if self.shift_px is None else round(self.shift_px, 4),
            "sigma_px": None if self.sigma_px is None else round(self.sigma_px, 5),
            "covariance_px2": None
            if self.covariance_px2 is None
            else [[float(v) for v in row] for row in self.covariance_px2],
            "residual_px": None if self.residual_px is None else round(self.residual_px, 5),
            "reason": self.reason,
            "details": self.details or {},
        }


def refused(kind: str, click_px, reason: str, **details) -> Refinement:
    """A Refinement without a refined point, with the reason."""
    return Refinement(
        kind, np.asarray(click_px, dtype=np.float64), None, None, None, reason, details or None
    )
