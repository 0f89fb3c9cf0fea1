"""The laser's arms measured freely: each its own direction and bow, their crossing the origin.

The localizer fits the crosshair with the arms' calibrated directions as a constraint (an
arm that disagrees with the other by more than its noise is refitted along the other's
direction, ``crosshair.fit_crosshair``), which is right for a calibrated laser and wrong for
calibrating one: an arm 0.5 deg off perpendicular would be bent back to 90 deg.  Here each
arm's line centres (``CrosshairFit.samples``, with the bow the rig already knew put back) are
taken into the robot frame the calibration defines (origin at the crosshair, +x along the
lattice axis ``forward``), and fitted with a free parabola across = a + b s + (k / 2) s^2
(Tukey-reweighted: glare, shadow edges and marker ink spoil single profiles).  Its tangent at
the crosshair gives the arm's direction, k its bow, and the two tangents cross at the
crosshair centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundgazer.geometry import apply_homography
from groundgazer.localize.crosshair import LINE_SAMPLE_CORRELATION, CrosshairFit, tukey_reweight

MIN_SAMPLES = 12


@dataclass(frozen=True)
class FreeArm:
    """One arm in the robot frame: direction at the crosshair (deg), bow (1/m, towards the
    arm's left), offset of its tangent from the origin (m, towards its left), the tangent's
    slope, the robust residual scale of its line centres (m), and the standard errors of
    direction and bow: an arm seen on one side of the crosshair only leaves its direction
    and bow entangled (a slope and a curvature fit one-sided data alike)."""

    angle_deg: float
    curvature_per_m: float
    offset_m: float
    slope: float
    sigma_m: float
    angle_se_deg: float  # standard errors (neighbouring profiles correlated)
    curvature_se_per_m: float
    bow_measured: bool = True  # False: the bow was the one known, only the direction was fitted
    # one-sigma uncertainties: the larger of the standard error and the block jackknife's
    # spread (``_block_jackknife``), which also sees a stretch of spoilt profiles
    angle_sigma_deg: float = 0.0
    curvature_sigma_per_m: float = 0.0


@dataclass(frozen=True)
class FreeArms:
    x: FreeArm
    y: FreeArm
    centre_lattice: np.ndarray  # (2,) where the two tangents cross, lattice squares


def fit_free_arms(
    fit: CrosshairFit,
    H_lattice_robot: np.ndarray,
    *,
    known_curvatures_per_m: tuple[float, float],
    origin_lattice: np.ndarray,
    forward_lattice: np.ndarray,
    square_m: float,
    clear: tuple[np.ndarray, np.ndarray] | None = None,
    max_bow_se_per_m: float = np.inf,
) -> FreeArms | None:
    """Both arms of ``fit`` (whose samples are in the robot frame of the rig that measured them,
    ``H_lattice_robot``, with ``known_curvatures_per_m`` taken out) fitted freely in the robot
    frame with origin ``origin_lattice`` and +x along ``forward_lattice``; None when an arm has
    fewer than ``MIN_SAMPLES`` usable line centres.  ``clear``: per arm, ``(N,)`` bool, the
    line centres to use (False: on clipped glare, where the line's profile is cut flat).
    An arm whose bow comes out less certain than ``max_bow_se_per_m`` keeps its known bow
    (``FreeArm.bow_measured`` False) and only its direction is fitted."""
    if fit.samples is None:
        return None
    f = np.asarray(forward_lattice, dtype=np.float64)
    f = f / np.linalg.norm(f)
    M = square_m * np.vstack([f, [-f[1], f[0]]])  # robot = M (lattice - origin)
    arms = []
    for axis, samples in enumerate(fit.samples):
        points = samples.points_m.copy()
        bow = 0.5 * known_curvatures_per_m[axis] * samples.stations_m**2
        if axis == 0:
            points[:, 1] += bow
        else:
            points[:, 0] -= bow
        lattice = apply_homography(H_lattice_robot, points)
        robot = (lattice - origin_lattice) @ M.T
        # along the arm and towards its left: the x arm's left is +y, the y arm's is -x
        along, across = (robot[:, 0], robot[:, 1]) if axis == 0 else (robot[:, 1], -robot[:, 0])
        weights = samples.weights if clear is None else np.where(clear[axis], samples.weights, 0.0)
        arm = _parabola(along, across, weights)
        if arm is not None and arm.curvature_se_per_m > max_bow_se_per_m:
            # one frame does not fix this bow: keep the one known, fit only the direction
            arm = _parabola(along, across, weights, curvature_per_m=known_curvatures_per_m[axis])
        if arm is None:
            return None
        arms.append(arm)
    x, y = arms
    # tangents: x arm  y = a_x + b_x x;  y arm  -x = a_y + b_y y  ->  x = -a_y - b_y y
    u = (-y.offset_m - y.slope * x.offset_m) / (1.0 + y.slope * x.slope)
    v = x.offset_m + x.slope * u
    centre_lattice = origin_lattice + np.linalg.solve(M, np.array([u, v]))
    return FreeArms(x, y, centre_lattice)


def _parabola(
    along: np.ndarray,
    across: np.ndarray,
    weights: np.ndarray,
    *,
    curvature_per_m: float | None = None,
) -> FreeArm | None:
    """across = a + b s + (k / 2) s^2, Tukey-weighted; k fixed at ``curvature_per_m`` if given."""
    ok = np.isfinite(along) & np.isfinite(across) & (weights > 0)
    if ok.sum() < MIN_SAMPLES:
        return None
    s, r, w0 = along[ok], across[ok], weights[ok]
    A = np.column_stack([np.ones_like(s), s, 0.5 * s * s])
    if curvature_per_m is not None:
        r = r - 0.5 * curvature_per_m * s * s
        A = A[:, :2]
    # start from the nominal arm (across = 0): the samples were taken across it, so the arm is
    # close, while one unweighted fit would let a run of spoilt profiles turn it
    theta = np.zeros(3)
    w, sigma = tukey_reweight(r, w0, w0)
    for _ in range(6):
        if (w > 0).sum() < MIN_SAMPLES:
            return None
        sw = np.sqrt(w)
        theta, *_ = np.linalg.lstsq(A * sw[:, None], r * sw, rcond=None)
        w, sigma = tukey_reweight(r - A @ theta, w0, w)
    a, b = float(theta[0]), float(theta[1])
    k = float(theta[2]) if curvature_per_m is None else float(curvature_per_m)
    used = w > 0
    wn = w[used] / w[used].mean()
    e = r[used] - A[used] @ theta
    s2 = float(wn @ (e * e)) / max(int(used.sum()) - A.shape[1], 1)
    try:
        cov = s2 * LINE_SAMPLE_CORRELATION * np.linalg.inv((A[used] * wn[:, None]).T @ A[used])
    except np.linalg.LinAlgError:
        return None
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    jack = _block_jackknife(s[used], r[used], A[used], w[used])
    angle_se = float(np.rad2deg(se[1]))
    curvature_se = float(se[2]) if curvature_per_m is None else 0.0
    return FreeArm(
        float(np.rad2deg(np.arctan(b))),
        k,
        a,
        b,
        float(sigma),
        angle_se,
        curvature_se,
        curvature_per_m is None,
        angle_sigma_deg=max(angle_se, float(np.rad2deg(jack[1]))),
        curvature_sigma_per_m=max(curvature_se, float(jack[2])) if curvature_per_m is None else 0.0,
    )


JACKKNIFE_BLOCKS = 8


def _block_jackknife(
    along: np.ndarray, across: np.ndarray, A: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """``(3,)`` block-jackknife standard errors of (offset, slope, curvature) (slope and
    curvature 0 where ``A`` has two columns): the arm cut into ``JACKKNIFE_BLOCKS`` runs of
    neighbouring profiles, refitted without each (Tukey weights kept).  The residuals'
    standard error assumes independent errors; glare's halo, a shadow edge or marker ink
    bias a whole run of profiles the same way, and the fit without that run moves by what
    the run pulled (Kuensch 1989, the block jackknife for dependent data)."""
    out = np.zeros(3)
    if len(along) < 2 * JACKKNIFE_BLOCKS:
        return out
    edges = np.quantile(along, np.linspace(0.0, 1.0, JACKKNIFE_BLOCKS + 1))
    block = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, JACKKNIFE_BLOCKS - 1)
    thetas = []
    for b in range(JACKKNIFE_BLOCKS):
        keep = (block != b) & (weights > 0)
        if keep.sum() < A.shape[1] + 2:
            continue
        sw = np.sqrt(weights[keep])
        theta, *_ = np.linalg.lstsq(A[keep] * sw[:, None], across[keep] * sw, rcond=None)
        thetas.append(theta)
    if len(thetas) < 3:
        return out
    t = np.array(thetas)
    n = len(t)
    se = np.sqrt((n - 1) / n * ((t - t.mean(axis=0)) ** 2).sum(axis=0))
    out[: len(se)] = se
    return out


__all__ = ["FreeArm", "FreeArms", "fit_free_arms"]
