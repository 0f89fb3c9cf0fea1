"""Labelling benchmark: how close refined clicks put labels (simulator) and corners (real photos).

**Simulator.** Per frame of a fixed-seed drive: the exact clicks (true projections of
the crosshair and its square's corners), then ``--repeats`` sets of clicks perturbed
by Gaussian noise of ``--sigma`` px per coordinate; each set gives a label from the
raw clicks and one from the refined clicks (``labeler.refine``, as the labeler's
server does: a point that cannot be refined keeps its click).  Errors against the
simulator's truth pose (x, y in mm, heading in deg): MAE, 99th percentile, max; the
same against the label of the exact clicks (the click's share alone); how often a
point could not be refined; whether the expected error (refinement residuals
through the label geometry) is the size of the error (RMS of error / sigma, 1 is
honest).  Presets: ``paper-still`` is ``paper`` without mount vibration (noise,
blur, Bayer, JPEG, speckle, light: every image effect, and the rig's nominal
calibration is the truth); ``paper`` adds the mount vibration the nominal
calibration does not know (a floor for any label, refined or not); ``clean``.

**Real photos** (``../shared/data/real/surround-view-floor/``, four fisheye photos of
a black/white mat; corners only).  X-corner candidates are the saddles of the
top-down view (built from each camera's yaml as the folder's README says), each
refined in the RAW photo; the refined corners, mapped to the top-down plane, name
their lattice cell (a robust fit of pitch, angle and offset) and a homography of
the lattice to the plane is fitted to them (RANSAC, then least squares).  Truth for
a corner = that lattice homography fitted WITHOUT the corner (leave-one-out),
mapped back to raw pixels; its own floor is the mat's irregularity (creases, uneven
squares), reported as the fit's residual.  Then ``--repeats`` clicks per corner with
``--sigma`` px noise, raw and refined, against that truth (raw px), and the
refinement's repeatability (refined from a noisy click vs refined from the truth).

usage: .venv/bin/python bench/label_bench.py [--frames 40] [--repeats 3] [--sigma 1.5]
       [--presets paper-still,clean,paper] [--no-real] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from groundgazer.camera import CameraModel  # noqa: E402
from groundgazer.geometry import wrap_deg  # noqa: E402
from groundgazer.sim import Simulator, preset  # noqa: E402
from groundgazer.sim.presets import SimConfig, with_overrides  # noqa: E402
from groundgazer.tuning import tune_process  # noqa: E402
from labeler import label_jacobian, label_pose  # noqa: E402
from labeler.label import propagate_uncertainty  # noqa: E402
from labeler.refine import POINT_KIND, refine_corner, refine_point  # noqa: E402
from labeler.refine.corner import CornerConfig  # noqa: E402
from labeler.synthetic import noisy_clicks, true_clicks  # noqa: E402

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REAL = PROJECT_ROOT.parent / "shared" / "data" / "real" / "surround-view-floor"
SURROUND_SIZES = {
    "front": (1200, 550),
    "back": (1200, 550),
    "left": (1600, 500),
    "right": (1600, 500),
}
NAMES = ("P5", "P1", "P2", "P3")
MAT_CONTRAST = 32.0  # ring contrast of a black/white mat corner (the paving's saddles: 10-30)


def preset_config(name: str) -> SimConfig:
    if name == "paper-still":
        return with_overrides(
            preset("paper"), vibration_pitch_deg=0.0, vibration_roll_deg=0.0, vibration_height_m=0.0
        )
    return preset(name)


def stats_row(values: np.ndarray) -> str:
    """| MAE | p99 | max | of the absolute values (N,)."""
    a = np.abs(values)
    return f"{a.mean():.3f} | {np.percentile(a, 99):.3f} | {a.max():.3f}"


@dataclass
class SimResult:
    preset: str
    frames: int = 0
    labels: int = 0
    raw: list[tuple[float, float, float]] = field(default_factory=list)
    refined: list[tuple[float, float, float]] = field(default_factory=list)
    refined_vs_exact: list[tuple[float, float, float]] = field(default_factory=list)
    exact: list[tuple[float, float, float]] = field(default_factory=list)
    sigma: list[tuple[float, float, float]] = field(default_factory=list)
    all_refined: list[bool] = field(default_factory=list)
    unrefined: dict[str, int] = field(default_factory=lambda: {n: 0 for n in NAMES})
    # per point: distance (px) of each refined click from the exact one
    point_px: dict[str, list[float]] = field(default_factory=lambda: {n: [] for n in NAMES})
    refine_ms: dict[str, list[float]] = field(
        default_factory=lambda: {"crosshair": [], "corner": []}
    )


def errors(label, truth) -> tuple[float, float, float]:
    return (
        (label.x_m - truth.x_m) * 1000.0,
        (label.y_m - truth.y_m) * 1000.0,
        float(wrap_deg(label.theta_deg - truth.theta_deg)),
    )


def bench_preset(name: str, *, frames: int, repeats: int, sigma: float, seed: int) -> SimResult:
    sim = Simulator(preset_config(name), seed=seed, frames=frames * 5)
    result = SimResult(name)
    for k in range(0, frames * 5, 5):
        image = sim.render(k)
        truth_frame = sim.render_truth(k)
        exact = true_clicks(truth_frame, floor=sim.floor)
        truth = sim.truth(k)
        kwargs = dict(rig=sim.rig, floor=sim.floor, corners_world_m=exact.corners_world_m)
        exact_label = label_pose(exact.crosshair_px, exact.corners_px, **kwargs)
        result.frames += 1
        for r in range(repeats):
            clicks = noisy_clicks(exact, sigma_px=sigma, seed=seed * 100_000 + k * 100 + r)
            points = np.vstack([clicks.crosshair_px[None], clicks.corners_px])
            exact_points = np.vstack([exact.crosshair_px[None], exact.corners_px])
            used, covariances = points.copy(), []
            refused = False
            for i, name_ in enumerate(NAMES):
                started = time.perf_counter()
                refined = refine_point(image, POINT_KIND[name_], points[i], rig=sim.rig)
                result.refine_ms[POINT_KIND[name_]].append((time.perf_counter() - started) * 1000)
                if refined.ok:
                    used[i] = refined.refined_px
                    covariances.append(refined.covariance_px2)
                    result.point_px[name_].append(float(np.hypot(*(used[i] - exact_points[i]))))
                else:
                    result.unrefined[name_] += 1
                    refused = True
                    covariances.append(np.eye(2))  # kept the click: 1 px
            try:
                raw_label = label_pose(points[0], points[1:], **kwargs)
                refined_label = label_pose(used[0], used[1:], **kwargs)
            except Exception as exc:  # a 1.5 px click on a small square can break the shape checks
                print(f"  {name} frame {k}: {exc}")
                continue
            J = label_jacobian(used[0], used[1:], **kwargs)
            result.raw.append(errors(raw_label, truth))
            result.refined.append(errors(refined_label, truth))
            result.refined_vs_exact.append(errors(refined_label, exact_label))
            result.exact.append(errors(exact_label, truth))
            result.sigma.append(propagate_uncertainty(J, covariances))
            result.all_refined.append(not refused)
            result.labels += 1
        print(f"  {name}: frame {k} done", flush=True)
    return result


def sim_table(results: list[SimResult], sigma: float) -> str:
    lines = [
        f"Clicks with {sigma:g} px Gaussian noise per coordinate; MAE | 99th | max of |error|.",
        "",
        "| preset | labels | label from | x mm | y mm | theta deg |",
        "|---|---|---|---|---|---|",
    ]
    for res in results:
        every = np.ones(len(res.refined), dtype=bool)
        refined_only = np.asarray(res.all_refined, dtype=bool)
        for what, values, rows in (
            ("raw clicks", res.raw, every),
            ("refined clicks (a point that cannot be refined keeps its click)", res.refined, every),
            ("refined clicks, labels with all four points refined", res.refined, refined_only),
            ("refined, vs exact-click label", res.refined_vs_exact, every),
            ("exact clicks (the geometry's floor)", res.exact, every),
        ):
            a = np.asarray(values)[rows]
            if not len(a):
                continue
            lines.append(
                f"| {res.preset} | {len(a)} | {what} | {stats_row(a[:, 0])} | {stats_row(a[:, 1])} | {stats_row(a[:, 2])} |"
            )
    lines += [
        "",
        "| preset | not refinable (P5 P1 P2 P3, of labels) | expected error: median sigma x/y mm, theta deg | RMS(error/sigma) x, y, theta | refine ms median: crosshair, corner |",
        "|---|---|---|---|---|",
    ]
    for res in results:
        s = np.asarray(res.sigma)
        z = np.asarray(res.refined_vs_exact) / s
        unrefined = " ".join(str(res.unrefined[n]) for n in NAMES)
        lines.append(
            f"| {res.preset} | {unrefined} (of {res.labels}) | {np.median(s[:, 0]):.3f} / {np.median(s[:, 1]):.3f}, {np.median(s[:, 2]):.4f} "
            f"| {np.sqrt(np.mean(z[:, 0] ** 2)):.2f}, {np.sqrt(np.mean(z[:, 1] ** 2)):.2f}, {np.sqrt(np.mean(z[:, 2] ** 2)):.2f} "
            f"| {np.median(res.refine_ms['crosshair']):.0f}, {np.median(res.refine_ms['corner']):.0f} |"
        )
    lines += [
        "",
        "| preset | point | refined (of labels) | refined point vs exact click, px: mean / 99th / max |",
        "|---|---|---|---|",
    ]
    for res in results:
        for name in NAMES:
            px = np.asarray(res.point_px[name])
            if len(px):
                lines.append(
                    f"| {res.preset} | {name} | {len(px)} of {res.labels} | {px.mean():.3f} / {np.percentile(px, 99):.3f} / {px.max():.3f} |"
                )
    return "\n".join(lines)


# ----------------------------------------------------------------------------------- real photos


@dataclass(frozen=True)
class SurroundCamera:
    """One surround-view camera: the fisheye model and the raw <-> top-down maps of its yaml."""

    camera: CameraModel
    K_new: np.ndarray
    P: np.ndarray
    size: tuple[int, int]

    def to_topdown(self, raw_px: np.ndarray) -> np.ndarray:
        normalized = self.camera.undistort_normalized(raw_px)
        undistorted = np.hstack([normalized, np.ones((len(normalized), 1))]) @ self.K_new.T
        ground = undistorted @ self.P.T
        return ground[:, :2] / ground[:, 2:3]

    def to_raw(self, topdown_px: np.ndarray) -> np.ndarray:
        points = np.hstack([topdown_px, np.ones((len(topdown_px), 1))]) @ np.linalg.inv(self.P).T
        normalized = (points @ np.linalg.inv(self.K_new).T)[:, :2] / (
            (points @ np.linalg.inv(self.K_new).T)[:, 2:3]
        )
        return self.camera.distort_normalized(normalized)


def load_surround(name: str) -> tuple[np.ndarray, np.ndarray, SurroundCamera]:
    fs = cv2.FileStorage(str(REAL / "yaml" / f"{name}.yaml"), cv2.FILE_STORAGE_READ)
    K, D, P = (fs.getNode(n).mat() for n in ("camera_matrix", "dist_coeffs", "project_matrix"))
    scale, shift = fs.getNode("scale_xy").mat().ravel(), fs.getNode("shift_xy").mat().ravel()
    fs.release()
    K_new = K.copy()
    K_new[0, 0] *= scale[0]
    K_new[1, 1] *= scale[1]
    K_new[0, 2] += shift[0]
    K_new[1, 2] += shift[1]
    image = cv2.imread(str(REAL / "images" / f"{name}.png"))
    camera = CameraModel("fisheye", 960, 640, K, D.ravel())
    map1, map2 = cv2.fisheye.initUndistortRectifyMap(
        K, D, np.eye(3), K_new, (960, 640), cv2.CV_16SC2
    )
    topdown = cv2.warpPerspective(
        cv2.remap(image, map1, map2, cv2.INTER_LINEAR), P, SURROUND_SIZES[name]
    )
    return (
        image,
        cv2.cvtColor(topdown, cv2.COLOR_BGR2GRAY),
        SurroundCamera(camera, K_new, P, SURROUND_SIZES[name]),
    )


def saddle_candidates(grey: np.ndarray, *, spacing: int = 12, share: float = 0.08) -> np.ndarray:
    """(N, 2) top-down pixels where the smoothed image has a strong saddle (-det Hessian), at
    least ``spacing`` px apart."""
    smooth = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), 2.0)
    ixx = cv2.Sobel(smooth, cv2.CV_32F, 2, 0, ksize=3)
    iyy = cv2.Sobel(smooth, cv2.CV_32F, 0, 2, ksize=3)
    ixy = cv2.Sobel(smooth, cv2.CV_32F, 1, 1, ksize=3)
    strength = ixy * ixy - ixx * iyy
    peaks = (strength == cv2.dilate(strength, np.ones((spacing, spacing)))) & (
        strength > share * float(strength.max())
    )
    ys, xs = np.nonzero(peaks)
    return np.stack([xs, ys], axis=1).astype(np.float64)


def lattice_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(lattice indices (N, 2) int, homography lattice -> plane (3, 3), inlier mask (N,)) for
    points (N, 2) on a square lattice of unknown pitch, angle and offset."""
    if len(points) < 8:
        return None
    tree = points[:, None, :] - points[None, :, :]
    distance = np.hypot(tree[..., 0], tree[..., 1]) + np.eye(len(points)) * 1e9
    nearest = np.argmin(distance, axis=1)
    steps = points[nearest] - points
    pitch = float(np.median(np.hypot(steps[:, 0], steps[:, 1])))
    angle = float(np.angle(np.mean(np.exp(4j * np.arctan2(steps[:, 1], steps[:, 0])))) / 4.0)
    c, s = np.cos(angle), np.sin(angle)
    rotated = points @ np.array([[c, -s], [s, c]])  # into the lattice's axes
    phase = np.angle(np.mean(np.exp(2j * np.pi * rotated / pitch), axis=0)) / (2 * np.pi) * pitch
    indices = np.round((rotated - phase) / pitch).astype(int)
    H, mask = cv2.findHomography(indices.astype(np.float64), points, cv2.RANSAC, 3.0)
    if H is None:
        return None
    for _ in range(3):  # re-read the indices through the fitted lattice, refit on the inliers
        back = cv2.perspectiveTransform(points[None], np.linalg.inv(H))[0]
        indices = np.round(back).astype(int)
        near = np.hypot(*(back - indices).T) < 0.2
        H, _ = cv2.findHomography(indices[near].astype(np.float64), points[near], 0)
        mask = near
    return indices, H, mask.astype(bool).ravel()


def leave_one_out_truth(
    cells: np.ndarray, corners_top: np.ndarray, cam: SurroundCamera, *, local: bool
) -> np.ndarray:
    """(N, 2) raw pixels where the lattice fitted to the OTHER corners puts each corner: a
    homography over the whole mat, or (``local``) an affine map of the corners within 2 cells
    (NaN where fewer than 5 are there)."""
    truth = np.full((len(cells), 2), np.nan)
    for i in range(len(cells)):
        others = np.arange(len(cells)) != i
        if local:
            others &= np.max(np.abs(cells - cells[i]), axis=1) <= 2
            if others.sum() < 5:
                continue
            A = np.column_stack([cells[others], np.ones(others.sum())]).astype(np.float64)
            coef, *_ = np.linalg.lstsq(A, corners_top[others], rcond=None)
            top = np.append(cells[i].astype(np.float64), 1.0)[None] @ coef
        else:
            H, _ = cv2.findHomography(cells[others].astype(np.float64), corners_top[others], 0)
            top = cv2.perspectiveTransform(cells[i : i + 1].astype(np.float64)[None], H)[0]
        truth[i] = cam.to_raw(top)[0]
    return truth


def real_photos(*, repeats: int, sigma: float, seed: int) -> tuple[str, dict]:
    rng = np.random.default_rng(seed)
    rows = []
    summary: dict = {}
    for name in SURROUND_SIZES:
        image, topdown, cam = load_surround(name)
        config = CornerConfig(search_px=4.0)  # the mat's corners are 15-60 raw px apart
        found_raw, found_top = [], []
        for candidate in cam.to_raw(saddle_candidates(topdown)):
            result = refine_corner(image, candidate, camera=cam.camera, config=config)
            # the mat's black/white corners, not the paving's grey saddles around it
            if result.ok and (result.details or {}).get("contrast", 0.0) >= MAT_CONTRAST:
                found_raw.append(result.refined_px)
        found_raw_arr = np.asarray(found_raw)
        found_top = cam.to_topdown(found_raw_arr)
        fitted = lattice_fit(found_top)
        if fitted is None:
            rows.append(f"| {name} | no lattice found |")
            continue
        indices, _, inliers = fitted
        corners_raw, corners_top, cells = (
            found_raw_arr[inliers],
            found_top[inliers],
            indices[inliers],
        )
        truths = {
            "lattice homography": leave_one_out_truth(cells, corners_top, cam, local=False),
            "local lattice (2 cells)": leave_one_out_truth(cells, corners_top, cam, local=True),
        }
        clicks = [
            [truth + rng.normal(0.0, sigma, 2) for _ in range(repeats)]
            for truth in truths["lattice homography"]
        ]
        refined_clicks = [
            [refine_corner(image, click, camera=cam.camera, config=config) for click in row]
            for row in clicks
        ]
        summary[name] = {"corners": int(len(cells))}
        for what, truth_raw_arr in truths.items():
            known = np.all(np.isfinite(truth_raw_arr), axis=1)
            floor_raw = np.hypot(*(corners_raw[known] - truth_raw_arr[known]).T)
            raw_err, refined_err, repeat_err, refused = [], [], [], 0
            for k in np.flatnonzero(known):
                truth, fixed = truth_raw_arr[k], corners_raw[k]
                for click, refined in zip(clicks[k], refined_clicks[k], strict=True):
                    # the clicks were drawn about the global truth: measure them from this one
                    raw_err.append(np.hypot(*(click - truth)))
                    if not refined.ok:
                        refused += 1
                        refined_err.append(np.hypot(*(click - truth)))
                        continue
                    refined_err.append(np.hypot(*(refined.refined_px - truth)))
                    repeat_err.append(np.hypot(*(refined.refined_px - fixed)))
            rows.append(
                f"| {name} | {what} | {int(known.sum())} | {np.median(floor_raw):.2f} / {np.percentile(floor_raw, 90):.2f} "
                f"| {np.mean(raw_err):.2f} / {np.percentile(raw_err, 99):.2f} | {np.mean(refined_err):.2f} / {np.percentile(refined_err, 99):.2f} "
                f"| {np.median(repeat_err):.3f} / {np.percentile(repeat_err, 99):.3f} | {refused} of {len(raw_err)} |"
            )
            summary[name][what] = {
                "corners": int(known.sum()),
                "truth_floor_px_median": float(np.median(floor_raw)),
                "raw_mean_px": float(np.mean(raw_err)),
                "refined_mean_px": float(np.mean(refined_err)),
                "repeat_median_px": float(np.median(repeat_err)),
                "refused": refused,
            }
    table = "\n".join(
        [
            f"Distances in raw pixels (960x640 photos), {repeats} clicks per corner with {sigma:g} px noise per coordinate.",
            "",
            "| camera | truth | corners | refined exact vs truth (the truth's floor): median / 90th | raw click vs truth: mean / 99th | refined click vs truth: mean / 99th | refined click vs refined exact: median / 99th | not refinable |",
            "|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    return table, summary


def main(argv: list[str] | None = None) -> int:
    tune_process()  # as the command line runs (one BLAS thread, buffers reused)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sigma", type=float, default=1.5)
    parser.add_argument("--presets", default="paper-still,clean,paper")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--no-real", action="store_true")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    print(
        f"# label_bench, {date.today()}, {platform.node()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, OpenCV {cv2.__version__}"
    )
    results = [
        bench_preset(
            name, frames=args.frames, repeats=args.repeats, sigma=args.sigma, seed=args.seed
        )
        for name in args.presets.split(",")
        if name
    ]
    print()
    print(sim_table(results, args.sigma))
    summary: dict = {"sim": {}}
    for res in results:
        summary["sim"][res.preset] = {
            what: {
                "mae": np.abs(np.asarray(values)).mean(axis=0).tolist(),
                "p99": np.percentile(np.abs(np.asarray(values)), 99, axis=0).tolist(),
            }
            for what, values in (("raw", res.raw), ("refined", res.refined))
        }
    if not args.no_real:
        if not REAL.is_dir():
            print(f"\nreal photos: {REAL} not found, skipped")
        else:
            table, summary["real"] = real_photos(
                repeats=args.repeats, sigma=args.sigma, seed=args.seed
            )
            print()
            print(table)
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
