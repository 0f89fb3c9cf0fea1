"""The accuracy and speed benchmark behind ``groundgazer bench``.

For each simulator preset: render a fixed-seed drive once (cached), localize
every frame on one core, and report the paper-style error table beside the
paper's Table I, coverage, wrong squares, frames/s and the time per stage.

Timing: the localizer runs on the lossless frame the simulator wrote (so
accuracy is not changed by a second compression); the decode cost of a
camera is measured separately by decoding the same frame encoded as JPEG
(quality 90), and frames/s = 1000 / (decode + localize) median ms.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from groundgazer.floor import load_floor
from groundgazer.metrics import ErrorTable, error_table
from groundgazer.poses import read_poses_csv
from groundgazer.rig import load_rig
from groundgazer.sources import ImageFolderSource

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PresetResult:
    preset: str
    frames: int
    seed: int
    table: ErrorTable
    decode_ms: float
    localize_ms: float
    stage_ms: dict[str, float] = field(default_factory=dict)
    status_counts: dict[str, int] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return 1000.0 / (self.decode_ms + self.localize_ms)

    def format(self) -> str:
        stages = ", ".join(f"{name} {ms:.2f}" for name, ms in self.stage_ms.items())
        statuses = ", ".join(
            f"{name} {count}" for name, count in sorted(self.status_counts.items())
        )
        return "\n".join(
            [
                self.table.format(
                    compare_paper=True,
                    title=f"== preset {self.preset}: {self.frames} frames, seed {self.seed} ==",
                ),
                f"statuses: {statuses}",
                f"speed (one core): {self.fps:.1f} frames/s = JPEG decode {self.decode_ms:.1f} ms + localize {self.localize_ms:.1f} ms (medians)",
                f"localize stages (median ms): {stages}",
            ]
        )

    def to_json(self) -> dict:
        return {
            "preset": self.preset,
            "frames": self.frames,
            "seed": self.seed,
            "table": self.table.to_json(),
            "decode_ms": self.decode_ms,
            "localize_ms": self.localize_ms,
            "fps": self.fps,
            "stage_ms": self.stage_ms,
            "status_counts": self.status_counts,
        }


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "groundgazer" / "bench"


def dataset_for(preset: str, *, frames: int, seed: int, cache_dir: Path, progress: bool) -> Path:
    """Render the preset's drive once; later runs reuse it (keyed by preset, frames, seed and version)."""
    from groundgazer.sim import preset as sim_preset
    from groundgazer.sim import write_dataset

    out = cache_dir / f"{preset}-f{frames}-s{seed}"
    stamp = out / "bench.json"
    key = {"preset": preset, "frames": frames, "seed": seed, "simulator": _simulator_fingerprint()}
    if stamp.is_file() and json.loads(stamp.read_text()) == key:
        return out
    log.info("rendering %d frames of preset %s (seed %d) into %s", frames, preset, seed, out)
    write_dataset(out, sim_preset(preset), frames=frames, seed=seed, progress=progress)
    stamp.write_text(json.dumps(key))
    return out


def _simulator_fingerprint() -> str:
    """A hash of the simulator's source, so a changed renderer never reuses stale cached frames."""
    import hashlib

    import groundgazer.sim

    digest = hashlib.sha256()
    for path in sorted(Path(groundgazer.sim.__file__).parent.glob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def run_preset(
    preset: str, *, frames: int, seed: int, cache_dir: Path, progress: bool = True
) -> PresetResult:
    from groundgazer.localize import Localizer

    cv2.setNumThreads(1)
    folder = dataset_for(preset, frames=frames, seed=seed, cache_dir=cache_dir, progress=progress)
    rig = load_rig(folder / "rig.yaml")
    floor = load_floor(folder / "floor.yaml")
    truth = read_poses_csv(folder / "ground_truth.csv")
    localizer = Localizer(rig, floor)
    decode_ms: list[float] = []
    localize_ms: list[float] = []
    stages: dict[str, list[float]] = {}
    fps = 1.0 / (truth[1].t - truth[0].t) if len(truth) > 1 and truth[1].t > truth[0].t else None
    source = ImageFolderSource(folder / "frames", fps=fps)
    iterator = source.frames()
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, total=len(source), desc=f"localize {preset}", unit="frame")
    for frame in iterator:
        if frame.image is not None:
            ok, jpeg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
            start = time.perf_counter()
            cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
            decode_ms.append((time.perf_counter() - start) * 1000)
        start = time.perf_counter()
        result = localizer.process(frame.image, t=frame.t, frame=frame.index)
        localize_ms.append((time.perf_counter() - start) * 1000)
        for name, ms in result.timings_ms.items():
            stages.setdefault(name, []).append(ms)
    poses = localizer.revised_poses()
    counts: dict[str, int] = {}
    for pose in poses:
        counts[str(pose.status)] = counts.get(str(pose.status), 0) + 1
    return PresetResult(
        preset=preset,
        frames=len(truth),
        seed=seed,
        table=error_table(truth, poses, floor=floor),
        decode_ms=statistics.median(decode_ms) if decode_ms else float("nan"),
        localize_ms=statistics.median(localize_ms),
        stage_ms={name: statistics.median(values) for name, values in stages.items()},
        status_counts=counts,
    )


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}"


def run_benchmark(
    presets: Sequence[str],
    *,
    frames: int,
    seed: int,
    cache_dir: Path | None = None,
    progress: bool = True,
) -> list[PresetResult]:
    cache = cache_dir or default_cache_dir()
    return [
        run_preset(name, frames=frames, seed=seed, cache_dir=cache, progress=progress)
        for name in presets
    ]
