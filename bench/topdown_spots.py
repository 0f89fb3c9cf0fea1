"""Spot survey of ``calibrate topdown`` on still frames of the `real` preset.

The robot stands at heading 90 deg at --spots spots drawn with
``numpy.random.default_rng(--seed)`` (x in 0.6-3.4 m, y in 0.6-2.4 m), once with
the fisheye of `paper` and once with a pinhole rig (that of
tests/groundgazer/test_localize_rigs.py).

Single frames: for each spot the refusal, or how far the camera height and tilt
this frame measures are from the frame's truth (vibration and body tilt
included) and the laser arms' directions and bows from the sim's, each with the
one-sigma uncertainty the frame gives it (error+-sigma; "-": not measured), and
which quantities ``calibrate topdown`` would not write or would write with a
note.  Then the coverage: how often |error| <= 1 and 2 sigma.

Several frames: the spots taken --group at a time (and all at once), combined as
``calibrate topdown IMAGE IMAGE ...`` does; errors of what is written against the
sim's rig (the mount without vibration).

usage: .venv/bin/python bench/topdown_spots.py [--spots 6] [--seed 0] [--group 3] [--drive 40]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from groundgazer.calibrate.topdown import TopDownCalibration, measure_topdown
from groundgazer.calibrate.topdown_frames import (
    QUANTITIES,
    Measured,
    camera_bearing_deg,
    camera_over_floor,
    combine_frames,
)
from groundgazer.errors import CalibrationError
from groundgazer.localize import Localizer
from groundgazer.rig import Rig
from groundgazer.sim import Simulator, StandStill, pinhole_rig, preset
from groundgazer.tuning import tune_process

RIGS: dict[str, dict] = {
    "fisheye": {},
    "pinhole": pinhole_rig(),
}


def true_values(sim: Simulator, *, frame_truth: bool) -> dict[str, float]:
    """The quantities' truth: camera height and tilt of this frame (``frame_truth``) or of
    the mount (and its bearing), and the sim's laser."""
    if frame_truth:
        height_m, tilt_deg = sim.render_truth(0).camera_over_robot()
    else:
        height_m, tilt_deg = camera_over_floor(sim.rig.require_topdown().H_robot_normalized)
    laser = sim.rig.extra["laser"]
    # the bearing of the crosshair from the camera: the mount's only (vibration moves it)
    bearing = (
        {}
        if frame_truth
        else {"bearing_deg": camera_bearing_deg(sim.rig.require_topdown().H_robot_normalized)}
    )
    return bearing | {
        "height_mm": 1000 * height_m,
        "tilt_deg": tilt_deg,
        "x_arm_deg": laser["x_arm_deg"],
        "y_arm_deg": laser["y_arm_deg"],
        "x_bow_per_m": laser["x_arm_curvature_per_m"],
        "y_bow_per_m": laser["y_arm_curvature_per_m"],
    }


def describe(measured: dict[str, Measured], truth: dict[str, float], covered: list[float]) -> str:
    """Each quantity's error and sigma; appends |error| / sigma to ``covered``."""
    parts = []
    for q in QUANTITIES:
        m = measured.get(q)
        if m is None or q not in truth:
            continue
        if not m.known:
            parts.append(f"{q} -")
            continue
        error = m.value - truth[q]
        covered.append(abs(error) / m.sigma)
        parts.append(f"{q} {error:+.3g}+-{m.sigma:.2g}")
    return ", ".join(parts)


def not_written(notes: tuple[str, ...]) -> str:
    """Which quantities the notes say were kept (not written) or written though uncertain."""

    def named(word: str) -> list[str]:
        return [
            q
            for q, (what, _, _) in QUANTITIES.items()
            if any(f"the {what} " in n and word in n for n in notes)
        ]

    kept, shaky = named("kept"), named("written all the same")
    left = sum("left out" in n for n in notes)
    return (
        (f"; not written: {' '.join(kept)}" if kept else "")
        + (f"; written, flagged uncertain: {' '.join(shaky)}" if shaky else "")
        + (f"; {left} frames left out" if left else "")
    )


def drive(lens: str, overrides: dict, rigs: dict[str, Rig], frames: int) -> None:
    """The `real` drive (seed 0) localized with each of ``rigs`` and with the sim's true
    rig (the drive's ``motion`` section, which calibration does not write, is the sim's):
    MAE of the position (mm), frames with a pose, wrong squares."""
    sim = Simulator(replace(preset("real"), **overrides), seed=0, frames=frames)
    images = [sim.render(k) for k in range(frames)]
    motion = {"motion": sim.rig.extra["motion"]}
    for name, rig in {"true rig": sim.rig, **rigs}.items():
        localizer = Localizer(replace(rig, extra={**rig.extra, **motion}), sim.floor)
        for k, image in enumerate(images):
            localizer.process(image, t=k / sim.fps, frame=k)
        errors, wrong = [], 0
        for pose in localizer.revised_poses():
            truth = sim.truth(pose.frame)
            if pose.x_m is None or pose.y_m is None or truth.x_m is None or truth.y_m is None:
                continue
            errors.append(np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000)
            wrong += pose.square != truth.square
        print(
            f"{lens} drive ({frames} frames) with {name}: MAE {np.mean(errors):.3f} mm, "
            f"{len(errors)} poses, {wrong} wrong squares"
        )


def main() -> None:
    tune_process()  # as the command line runs (one BLAS thread, buffers reused)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spots", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--group", type=int, default=3)
    parser.add_argument(
        "--drive",
        type=int,
        default=0,
        metavar="N",
        help="also localize the N-frame `real` drive with each lens's first single-frame rig, "
        "its first --group rig and the sim's true rig",
    )
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    spots = [
        (float(rng.uniform(0.6, 3.4)), float(rng.uniform(0.6, 2.4))) for _ in range(args.spots)
    ]
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    written, covered = 0, list[float]()
    for lens, overrides in RIGS.items():
        frames: list[tuple[str, TopDownCalibration]] = []
        mount: dict[str, float] = {}
        for x, y in spots:
            sim = Simulator(replace(preset("real"), **overrides), seed=0, frames=1)
            sim.trajectory = StandStill(x, y, 90.0)
            image = sim.render(0)
            prior = Rig(camera=sim.rig.camera)
            start = time.process_time()
            try:
                frame = measure_topdown(image, prior, sim.floor)
            except CalibrationError as error:
                print(f"{lens} ({x:.3f}, {y:.3f}) refused: {error}")
                continue
            cpu = time.process_time() - start
            try:
                notes = combine_frames([frame], prior, names=["the frame"]).notes
                written += 1
            except CalibrationError as error:
                notes = (f"refused: {error}",)
            frames.append((f"({x:.3f}, {y:.3f})", frame))
            mount = true_values(sim, frame_truth=False)
            line = describe(dict(frame.measured), true_values(sim, frame_truth=True), covered)
            print(
                f"{lens} ({x:.3f}, {y:.3f}) {line}; {len(frame.corners_px)} corners, "
                f"{cpu:.1f} s CPU{not_written(notes)}"
            )
        groups = [frames[k : k + args.group] for k in range(0, len(frames), args.group)]
        rigs: dict[str, Rig] = {}
        if frames:
            name, first = frames[0]
            rigs[f"1 frame {name}"] = combine_frames([first], prior, names=[name]).rig
        for group in [*groups, frames] if len(groups) > 1 else groups:
            if len(group) < 2:
                continue
            names = [name for name, _ in group]
            try:
                combined = combine_frames(
                    [f for _, f in group], Rig(camera=group[0][1].rig.camera), names=names
                )
            except CalibrationError as error:
                print(f"{lens} {len(group)} frames {' '.join(names)} refused: {error}")
                continue
            line = describe(combined.measured, mount, [])
            print(
                f"{lens} {len(group)} frames {' '.join(names)}: {line}{not_written(combined.notes)}"
            )
            if len(rigs) == 1:
                rigs[f"{len(group)} frames {' '.join(names)}"] = combined.rig
        if args.drive:
            drive(lens, overrides, rigs, args.drive)
    z = np.array(covered)
    print(
        f"rig written for {written} of {len(spots) * len(RIGS)} spots; single frames: "
        f"|error| <= 1 sigma in {(z <= 1).sum()} of {len(z)} measured quantities "
        f"({100 * (z <= 1).mean():.0f} %), <= 2 sigma in {(z <= 2).sum()} ({100 * (z <= 2).mean():.0f} %)"
    )


if __name__ == "__main__":
    main()
