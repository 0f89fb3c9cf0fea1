"""Frame budget benchmark: what one JPEG frame costs on one core, decode and localizer stages.

For each preset's fixed-seed drive, every frame is encoded as JPEG (quality --quality, as
the bench and a camera would send it) and, interleaved per frame so that load from other
processes hits all alike, timed in CPU time (``time.thread_time``) on one core
(OMP_NUM_THREADS=1, cv2.setNumThreads(1)):

- ``cv2.imdecode`` of the whole frame (today's decode),
- PyTurboJPEG's whole decode (the same pixels; the candidate binding),
- the region the localizer asks for (``Localizer.wanted_region``), losslessly cropped and
  decoded (``decode_jpeg_region`` forced to crop),
- the lossless crop of one MCU: the entropy decoding of the whole scan that no partial
  decode of a frame without restart markers avoids (the bound),
- the same frame with a restart marker every MCU row (``IMWRITE_JPEG_RST_INTERVAL``): its
  whole decode and its region decode,
- the localizer on the whole decoded frame (CPU time; its per-stage times as it reports
  them, wall clock).

Prints a markdown table per preset: medians in ms, frames/s before (cv2.imdecode +
localize) and after (the cheaper of whole and region decode + localize), the decode's
share of the frame cost, and the load average before and after.

usage: .venv/bin/python bench/frame_budget_bench.py [--presets paper,hard] [--frames 40]
       [--seed 0] [--quality 90] [--data PRESET=FOLDER ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from groundgazer import jpeg  # noqa: E402
from groundgazer.bench import dataset_for, default_cache_dir, machine_description  # noqa: E402
from groundgazer.floor import load_floor  # noqa: E402
from groundgazer.jpeg import PixelBox, decode_jpeg, decode_jpeg_region  # noqa: E402
from groundgazer.localize import Localizer  # noqa: E402
from groundgazer.rig import load_rig  # noqa: E402
from groundgazer.tuning import tune_process  # noqa: E402

STAGES = ("lattice", "corners", "crosshair", "identity", "markers", "total")


def cpu_ms(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[float, Any]:
    """CPU time of ``fn(*args, **kwargs)`` on this thread (ms) and its result."""
    start = time.thread_time()
    out = fn(*args, **kwargs)
    return (time.thread_time() - start) * 1000.0, out


def encode(image: np.ndarray, quality: int, *, restart_rows: bool) -> bytes:
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    if restart_rows:
        params += [cv2.IMWRITE_JPEG_RST_INTERVAL, image.shape[1] // 16]  # one per MCU row
    ok, data = cv2.imencode(".jpg", image, params)
    if not ok:
        raise RuntimeError("cv2.imencode failed")
    return data.tobytes()


def run_preset(folder: Path, *, frames: int, quality: int) -> dict[str, object]:
    rig, floor = load_rig(folder / "rig.yaml"), load_floor(folder / "floor.yaml")
    size = rig.camera.size
    paths = sorted((folder / "frames").iterdir())[:frames]
    localizer = Localizer(rig, floor)
    times: dict[str, list[float]] = {}
    sizes_kb: list[float] = []
    region_share: list[float] = []

    def add(name: str, ms: float) -> None:
        times.setdefault(name, []).append(ms)

    one_mcu = PixelBox(0, 0, 16, 16)
    turbo = jpeg._turbojpeg()
    for k, path in enumerate(paths):
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        data = encode(image, quality, restart_rows=False)
        data_rst = encode(image, quality, restart_rows=True)
        sizes_kb.append(len(data) / 1000)
        box = localizer.wanted_region()
        region_box = box if box is not None else PixelBox.whole(size)
        region_share.append(region_box.width * region_box.height / (size[0] * size[1]))
        buffer = np.frombuffer(data, dtype=np.uint8)
        add("decode cv2.imdecode grey (reference)", cpu_ms(cv2.imdecode, buffer, 0)[0])
        ms, decoded = cpu_ms(decode_jpeg, data)  # cv2.imdecode again: what the localizer gets
        add("decode cv2.imdecode", ms)
        if turbo is not None:
            add("decode TurboJPEG whole", cpu_ms(turbo.decode, data)[0])
        crop = {"frame_size": size, "crop_pays_fraction": 1.0}
        add("decode region (crop + decode)", cpu_ms(decode_jpeg_region, data, box, **crop)[0])
        add("entropy bound (crop of one MCU)", cpu_ms(decode_jpeg_region, data, one_mcu, **crop)[0])
        add("restart rows: decode whole", cpu_ms(decode_jpeg, data_rst)[0])
        add("restart rows: decode region", cpu_ms(decode_jpeg_region, data_rst, box, **crop)[0])
        ms, result = cpu_ms(localizer.process, decoded, t=k / 8.33, frame=k)
        add("localize (CPU)", ms)
        for stage in STAGES:
            if stage in result.timings_ms:
                add(f"stage {stage} (wall)", result.timings_ms[stage])
    medians = {name: statistics.median(values) for name, values in times.items()}
    medians["frame kB"] = statistics.median(sizes_kb)
    medians["region share of the frame"] = statistics.median(region_share)
    return medians


def main() -> None:
    tune_process()  # as the command line runs (one BLAS thread, buffers reused)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="paper,hard")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quality", type=int, default=90)
    parser.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="PRESET=FOLDER",
        help="use this `groundgazer simulate` folder for PRESET instead of rendering",
    )
    args = parser.parse_args()
    cv2.setNumThreads(1)
    given = dict(item.split("=", 1) for item in args.data)
    print(f"machine: {machine_description()}; JPEG backend: {jpeg.jpeg_backend()}")
    for preset in args.presets.split(","):
        folder = (
            Path(given[preset])
            if preset in given
            else dataset_for(
                preset,
                frames=args.frames,
                seed=args.seed,
                cache_dir=default_cache_dir(),
                progress=True,
            )
        )
        load_before = os.getloadavg()
        m = run_preset(folder, frames=args.frames, quality=args.quality)
        load_after = os.getloadavg()
        localize = m["localize (CPU)"]
        before = m["decode cv2.imdecode"]
        after = min(m["decode cv2.imdecode"], m["decode region (crop + decode)"])
        print(
            f"\n### {preset}: {args.frames} frames, seed {args.seed}, quality {args.quality}, "
            f"{m['frame kB']:.0f} kB a frame, region {100 * m['region share of the frame']:.0f} % "
            f"of the frame; load average {load_before[0]:.1f} before, {load_after[0]:.1f} after\n"
        )
        print("| what | median ms (CPU, one core) |\n|---|---|")
        for name, value in m.items():
            if name not in ("frame kB", "region share of the frame"):
                print(f"| {name} | {value:.2f} |")
        print(
            f"| **frames/s before** (cv2.imdecode + localize) | **{1000 / (before + localize):.1f}** |"
        )
        print(
            f"| **frames/s after** (best decode + localize) | **{1000 / (after + localize):.1f}** |"
        )
        print(
            f"| decode share of the frame before / after | {before / (before + localize):.0%} / "
            f"{after / (after + localize):.0%} |"
        )
        bound = m["entropy bound (crop of one MCU)"]
        print(
            f"| frames/s at the entropy bound (bound + localize) | {1000 / (bound + localize):.1f} |"
        )


if __name__ == "__main__":
    main()
