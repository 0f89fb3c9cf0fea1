"""Marker benchmark: QR vs ArUco detection time on simulated frames, and localization accuracy with an ArUco floor.

Times on one core (cv2.setNumThreads(1)), median and 90th percentile over the
frames of a fixed-seed `paper` drive (per frame the best of --repeats runs, all
methods interleaved, so load from other processes hits them alike), for each
way of finding markers:

- QR, zxing-cpp on the localizer's wide top-down view (remap + decode),
- QR, cv2.QRCodeDetector on the full frame (detectAndDecodeMulti; reference),
- ArUco, cv2.aruco on the full frame,
- ArUco, cv2.aruco on the same wide top-down view (remap + detect), with
  OpenCV's default parameters and with a single adaptive-threshold pass,
- the localizer's own ``detect_markers`` on its marker window, for each floor.

Then localizes the `paper` preset on an ArUco floor (and, with --compare-qr,
on the default QR floor with the same seed) and prints the paper-style table.

usage: .venv/bin/python bench/markers_bench.py [--frames 12] [--accuracy-frames 60] [--seed 0] [--compare-qr]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import zxingcpp  # noqa: E402

from groundgazer.cvcompat import ids1  # noqa: E402
from groundgazer.floor import FloorMap, default_floor  # noqa: E402
from groundgazer.floormaker import make_floor  # noqa: E402
from groundgazer.localize import LocalizerConfig, detect_markers, localize_frames  # noqa: E402
from groundgazer.localize.regions import square_window  # noqa: E402
from groundgazer.markers.aruco import aruco_dictionary  # noqa: E402
from groundgazer.metrics import error_table  # noqa: E402
from groundgazer.sim import Simulator, preset  # noqa: E402
from groundgazer.tuning import tune_process  # noqa: E402


@dataclasses.dataclass
class Method:
    name: str
    floor: str  # "qr" | "aruco"
    run: Callable[[np.ndarray], int]  # BGR frame -> number of markers decoded
    times_ms: list[float] = dataclasses.field(default_factory=list)
    decoded: list[int] = dataclasses.field(default_factory=list)

    def row(self) -> str:
        times = sorted(self.times_ms)
        p90 = times[min(len(times) - 1, int(round(0.9 * (len(times) - 1))))]
        seen = sum(1 for d in self.decoded if d > 0) / len(self.decoded)
        return (
            f"{self.name:<44}{statistics.median(times):9.2f}{p90:9.2f}"
            f"{seen * 100:10.0f}%{np.mean(self.decoded):10.2f}"
        )


def _frames(floor: FloorMap, *, count: int, seed: int) -> tuple[Simulator, list[np.ndarray]]:
    sim = Simulator(dataclasses.replace(preset("paper"), floor=floor), seed=seed, frames=count)
    return sim, [sim.render(k) for k in range(count)]


def _methods(sim_qr: Simulator, sim_aruco: Simulator) -> list[Method]:
    config = LocalizerConfig()
    window = square_window(
        sim_qr.rig, side_m=config.marker_view_m, m_per_px=config.marker_m_per_px, top_down=True
    )
    qr_detector = cv2.QRCodeDetector()
    dictionary = aruco_dictionary("DICT_4X4_250")
    aruco = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    # One adaptive-threshold pass instead of OpenCV's three (window sizes 3, 13, 23): markers in the
    # top-down view all have about the same size in pixels, so one window suits them all.
    single_pass = cv2.aruco.DetectorParameters()
    single_pass.adaptiveThreshWinSizeMin = single_pass.adaptiveThreshWinSizeMax = 15
    aruco_fast = cv2.aruco.ArucoDetector(dictionary, single_pass)

    def gray(frame: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)

    def zxing_topdown(frame: np.ndarray) -> int:
        return len(
            zxingcpp.read_barcodes(
                window.sample(gray(frame)), formats=zxingcpp.BarcodeFormat.QRCode
            )
        )

    def opencv_qr_full(frame: np.ndarray) -> int:
        ok, texts, _points, _codes = qr_detector.detectAndDecodeMulti(gray(frame))
        return sum(1 for t in texts if t) if ok else 0

    def aruco_full(frame: np.ndarray) -> int:
        _corners, ids, _rejected = aruco.detectMarkers(gray(frame))
        return len(ids1(ids))

    def aruco_topdown(frame: np.ndarray) -> int:
        _corners, ids, _rejected = aruco.detectMarkers(window.sample(gray(frame)))
        return len(ids1(ids))

    def aruco_topdown_single_pass(frame: np.ndarray) -> int:
        _corners, ids, _rejected = aruco_fast.detectMarkers(window.sample(gray(frame)))
        return len(ids1(ids))

    def localizer(sim: Simulator) -> Callable[[np.ndarray], int]:
        marker_window = square_window(
            sim.rig, side_m=config.marker_view_m, m_per_px=config.marker_m_per_px, top_down=True
        )
        return lambda frame: len(
            detect_markers(frame, floor=sim.floor, rig=sim.rig, window=marker_window)
        )

    return [
        Method("QR  zxing-cpp, wide top-down view", "qr", zxing_topdown),
        Method("QR  cv2.QRCodeDetector, full frame", "qr", opencv_qr_full),
        Method("QR  localizer detect_markers", "qr", localizer(sim_qr)),
        Method("ArUco cv2.aruco, full frame", "aruco", aruco_full),
        Method("ArUco cv2.aruco, wide top-down view", "aruco", aruco_topdown),
        Method("ArUco cv2.aruco 1 threshold pass, top-down", "aruco", aruco_topdown_single_pass),
        Method("ArUco localizer detect_markers", "aruco", localizer(sim_aruco)),
    ]


def _time_all(
    methods: list[Method], frames_by_floor: dict[str, list[np.ndarray]], *, repeats: int
) -> None:
    """Per frame, every method in turn, best of ``repeats``: other load on the machine hits all methods alike."""
    for method in methods:
        method.run(frames_by_floor[method.floor][0])  # warm-up (lazy tables, caches)
    for index in range(len(frames_by_floor["qr"])):
        for method in methods:
            frame = frames_by_floor[method.floor][index]
            best = float("inf")
            for _ in range(repeats):
                start = time.perf_counter()
                decoded = method.run(frame)
                best = min(best, (time.perf_counter() - start) * 1000)
            method.decoded.append(decoded)
            method.times_ms.append(best)


def _accuracy(floor: FloorMap, *, frames: int, seed: int, title: str) -> str:
    sim = Simulator(dataclasses.replace(preset("paper"), floor=floor), seed=seed, frames=frames)
    estimate = localize_frames(
        ((k, k / sim.fps, sim.render(k)) for k in range(frames)), sim.rig, floor, progress=True
    )
    truth = [sim.truth(k) for k in range(frames)]
    return error_table(truth, estimate, floor=floor).format(compare_paper=True, title=title)


def main() -> None:
    tune_process()  # as the command line runs (one BLAS thread, buffers reused)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--frames", type=int, default=12, help="frames per floor for the timing table"
    )
    parser.add_argument(
        "--accuracy-frames",
        type=int,
        default=60,
        help="frames of the paper preset on the ArUco floor (0: skip)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--repeats", type=int, default=3, help="timing runs per frame and method (the best counts)"
    )
    parser.add_argument(
        "--compare-qr",
        action="store_true",
        help="also localize the default QR floor with the same seed",
    )
    args = parser.parse_args()
    cv2.setNumThreads(1)

    qr_floor = default_floor()
    aruco_floor = make_floor(
        columns=qr_floor.columns, rows=qr_floor.rows, square_m=qr_floor.square_size_m, kind="aruco"
    )
    sim_qr, qr_frames = _frames(qr_floor, count=args.frames, seed=args.seed)
    sim_aruco, aruco_frames = _frames(aruco_floor, count=args.frames, seed=args.seed)
    methods = _methods(sim_qr, sim_aruco)
    _time_all(methods, {"qr": qr_frames, "aruco": aruco_frames}, repeats=args.repeats)

    width, height = sim_qr.rig.camera.size
    print(
        f"marker detection, paper preset, {args.frames} frames of {width}x{height}, seed {args.seed}, one thread"
    )
    print(f"{'method':<44}{'median':>9}{'p90':>9}{'frames':>11}{'markers':>10}")
    print(f"{'':<44}{'ms':>9}{'ms':>9}{'w/ marker':>11}{'/frame':>10}")
    for method in methods:
        print(method.row())
    by_name = {m.name: statistics.median(m.times_ms) for m in methods}
    full_qr = by_name["QR  cv2.QRCodeDetector, full frame"]
    print()
    print("speed-up over full-frame cv2.QRCodeDetector (ratio of median ms):")
    for method in methods:
        if method.name != "QR  cv2.QRCodeDetector, full frame":
            print(f"  {method.name:<44}{full_qr / by_name[method.name]:7.1f}x")
    zxing = by_name["QR  zxing-cpp, wide top-down view"]
    print("speed-up over QR zxing-cpp on the same top-down view:")
    for name in (
        "ArUco cv2.aruco, wide top-down view",
        "ArUco cv2.aruco 1 threshold pass, top-down",
    ):
        print(f"  {name:<44}{zxing / by_name[name]:7.1f}x")

    if args.accuracy_frames > 0:
        print()
        print(
            _accuracy(
                aruco_floor,
                frames=args.accuracy_frames,
                seed=args.seed,
                title=f"== paper preset, ArUco floor (DICT_4X4_250), {args.accuracy_frames} frames, seed {args.seed} ==",
            )
        )
        if args.compare_qr:
            print()
            print(
                _accuracy(
                    qr_floor,
                    frames=args.accuracy_frames,
                    seed=args.seed,
                    title=f"== paper preset, QR floor, {args.accuracy_frames} frames, seed {args.seed} ==",
                )
            )


if __name__ == "__main__":
    main()
