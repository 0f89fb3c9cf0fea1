"""Spot survey of ``calibrate topdown`` on still frames of the `real` preset.

The robot stands at heading 90 deg at --spots spots drawn with
``numpy.random.default_rng(--seed)`` (x in 0.6-3.4 m, y in 0.6-2.4 m), once with
the fisheye of `paper` and once with a pinhole rig (that of
tests/groundgazer/test_localize_rigs.py).  For each: the refusal, or how far the
calibrated camera height and tilt are from the frame's truth (vibration and body
tilt included) and the laser arms' directions and bows from the sim's.

usage: .venv/bin/python bench/topdown_spots.py [--spots 6] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from groundgazer.calibrate.topdown import calibrate_topdown
from groundgazer.errors import CalibrationError
from groundgazer.rig import Rig
from groundgazer.sim import Simulator, pinhole_rig, preset

RIGS: dict[str, dict] = {
    "fisheye": {},
    "pinhole": pinhole_rig(),
}


class StandStill:
    """The robot at one pose (the simulator asks pose(t) and velocity(t))."""

    def __init__(self, x: float, y: float, theta_deg: float) -> None:
        self._pose = (x, y, theta_deg)

    def pose(self, t: float) -> tuple[float, float, float]:
        return self._pose

    def velocity(self, t: float, **_: float) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spots", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    spots = [
        (float(rng.uniform(0.6, 3.4)), float(rng.uniform(0.6, 2.4))) for _ in range(args.spots)
    ]
    written = 0
    for lens, overrides in RIGS.items():
        for x, y in spots:
            sim = Simulator(replace(preset("real"), **overrides), seed=0, frames=1)
            sim.trajectory = StandStill(x, y, 90.0)  # type: ignore[assignment]  # a stub Loop
            frame = sim.render(0)
            start = time.process_time()
            try:
                result = calibrate_topdown(frame, Rig(camera=sim.rig.camera), sim.floor)
            except CalibrationError as error:
                print(f"{lens} ({x:.3f}, {y:.3f}) refused: {error}")
                continue
            cpu = time.process_time() - start
            written += 1
            height, tilt = sim.render_truth(0).camera_over_robot()
            laser, truth = result.rig.extra["laser"], sim.rig.extra["laser"]
            d = {key: laser[key] - truth[key] for key in truth}
            print(
                f"{lens} ({x:.3f}, {y:.3f}) height {1000 * (result.camera_height_m - height):+.2f} mm, "
                f"tilt {result.camera_tilt_deg - tilt:+.3f} deg, arms {d['x_arm_deg']:+.3f} "
                f"{d['y_arm_deg']:+.3f} deg, bows {d['x_arm_curvature_per_m']:+.4f} "
                f"{d['y_arm_curvature_per_m']:+.4f} /m, {len(result.corners_px)} corners, "
                f"{result.residual_px:.2f} px RMS, {cpu:.1f} s CPU"
            )
    print(f"rig written for {written} of {len(spots) * len(RIGS)} spots")


if __name__ == "__main__":
    main()
