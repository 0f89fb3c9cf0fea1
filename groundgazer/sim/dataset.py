"""``write_dataset``: a simulated drive on disk, the layout ``groundgazer simulate`` promises.

DIR/frames/000000.png ...   the rendered frames (PNG of the JPEG-round-tripped image, if JPEG is on)
DIR/ground_truth.csv        one row per frame (poses.write_poses_csv)
DIR/rig.yaml                the true rig (camera, topdown from the mount, crosshair, mount)
DIR/floor.yaml              the floor map
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
from tqdm import tqdm

from groundgazer.floor import save_floor
from groundgazer.poses import write_poses_csv
from groundgazer.rig import save_rig
from groundgazer.sim.presets import SimConfig, SimConfigError
from groundgazer.sim.simulator import Simulator

log = logging.getLogger(__name__)


def write_dataset(
    out_dir: str | Path, cfg: SimConfig, *, frames: int, seed: int = 0, progress: bool = True
) -> Path:
    """Render ``frames`` frames of ``cfg`` with ``seed`` into ``out_dir``; returns the directory."""
    if not isinstance(frames, int) or frames <= 0:
        raise SimConfigError(f"frames: expected a positive integer, got {frames!r}")
    sim = Simulator(cfg, seed=seed, frames=frames)  # checks the request before touching the disk
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SimConfigError(f"{out}: exists and is not a directory")
    frames_dir = out / "frames"
    try:
        frames_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SimConfigError(
            f"{out}: cannot create the output directory ({exc.strerror})"
        ) from None
    # Frames left over from a longer earlier run would not match the new ground truth.
    stale = [p for p in frames_dir.glob("[0-9]" * 6 + ".png") if int(p.stem) >= frames]
    for path in stale:
        path.unlink()
    if stale:
        log.info("removed %d frames of an earlier, longer run from %s", len(stale), frames_dir)
    save_floor(sim.floor, out / "floor.yaml")
    save_rig(sim.rig, out / "rig.yaml")
    for k in tqdm(range(frames), desc=f"simulate {cfg.name}", unit="frame", disable=not progress):
        path = frames_dir / f"{k:06d}.png"
        if not cv2.imwrite(str(path), sim.render(k)):
            raise SimConfigError(f"{path}: cannot write the frame")
    write_poses_csv(out / "ground_truth.csv", (sim.truth(k) for k in range(frames)))
    log.info("wrote %d frames of preset %s (seed %d) to %s", frames, cfg.name, seed, out)
    return out
