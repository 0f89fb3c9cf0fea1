"""Finished runs written straight into a server's database and data dir, as the server stores them.

No localizer or simulator runs, so the tests that read such runs stay fast.

- ``store_finished_run``: a run with its rig, floor, pose rows and kept frames
  (used by the label and score tests and by the browser tests).
- ``seed_run`` / ``SeededRun``: the label and score tests' run.  A known rig
  (camera + mount, so exact clicks follow by projection:
  ``labeler.synthetic.mount_truth``), the default floor, a pose row for every
  frame (the "estimate": truth plus ``ESTIMATE_ERROR``) and kept frames every
  ``KEEP_EVERY`` frames.  Its fixtures (``make_client``, ``client``,
  ``seeded``) are in tests/server/conftest.py.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from fastapi.testclient import TestClient
from sqlmodel import Session

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap, default_floor, save_floor
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Crosshair, Mount, Rig, save_rig, topdown_from_mount
from labeler.synthetic import Clicks, mount_truth, true_clicks
from server import crud
from server.models import FrameRecord, RunStatus
from server.settings import Settings

FRAMES = 40
KEEP_EVERY = 5
# The estimate's error on every frame: +0.8 mm in x, -0.4 mm in y, +0.25 deg.
ESTIMATE_ERROR = (0.0008, -0.0004, 0.25)
INSERT_BATCH = 20_000  # pose rows per insert


def store_finished_run(
    settings: Settings,
    engine,
    *,
    rig: Rig,
    floor: FloorMap,
    poses: Sequence[Pose],
    kept: Mapping[int, np.ndarray] | None = None,
    source: str,
    name: str,
    jpeg_quality: int = 95,
    source_fps: float | None = None,
    **run_fields,
) -> int:
    """A finished run: rig and floor in its folder, ``poses`` as its rows, ``kept`` (frame -> BGR
    image) as its kept JPEG frames (reason ``every_n``); ``run_fields`` are further run columns
    (e.g. ``stopped_at``).  Returns the run's id."""
    kept = kept or {}
    by_frame = {pose.frame: pose for pose in poses}
    with Session(engine) as session:
        run = crud.create_run(
            session, source=source, name=name, status=RunStatus.FINISHED, source_fps=source_fps
        )
        run_id = int(run.id)
        run_dir = settings.run_dir(run_id)
        (run_dir / "frames").mkdir(parents=True)
        save_rig(rig, run_dir / "rig.yaml")
        save_floor(floor, run_dir / "floor.yaml")
        for start in range(0, len(poses), INSERT_BATCH):
            crud.insert_poses(session, run_id=run_id, poses=poses[start : start + INSERT_BATCH])
        records = []
        for k, image in kept.items():
            relative = Path("runs") / str(run_id) / "frames" / f"{k:06d}.jpg"
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
            assert ok
            (settings.data_dir / relative).write_bytes(jpeg.tobytes())
            records.append(
                FrameRecord(
                    run_id=run_id,
                    frame=k,
                    t=by_frame[k].t,
                    width=rig.camera.width,
                    height=rig.camera.height,
                    path=str(relative),
                    reason="every_n",
                )
            )
        crud.add_frame_records(session, records=records)
        crud.update_run(
            session,
            run_id=run_id,
            rig_path=f"runs/{run_id}/rig.yaml",
            floor_path=f"runs/{run_id}/floor.yaml",
            frames=len(poses),
            poses=sum(pose.has_pose for pose in poses),
            kept_frames=len(records),
            **run_fields,
        )
    return run_id


def store_recorded_drive(settings: Settings, engine, poses: Sequence[Pose], *, name: str) -> int:
    """``poses`` as a finished run of a recorded drive at the paper's camera rate, on the small
    test rig and the default floor (a browser test's stored history)."""
    from server.models import utc_now
    from server.testing import small_rig

    return store_finished_run(
        settings,
        engine,
        rig=small_rig(),
        floor=default_floor(),
        poses=poses,
        source="recorded-drive.mp4",
        name=name,
        source_fps=25.0 / 3.0,
        stopped_at=utc_now(),
    )


def estimate_from(
    truth: Pose, error: tuple[float, float, float], *, floor: FloorMap | None = None
) -> Pose:
    """``truth`` moved by ``error`` (m, m, deg), measured and anchored: an estimate with a known
    error.  Its square is the truth's or, given ``floor``, the one the moved position lies in."""
    dx, dy, dtheta = error
    x_m, y_m = truth.x_m + dx, truth.y_m + dy
    square = floor.square_of(np.array([x_m, y_m])) if floor is not None else truth.square
    return Pose(
        truth.frame,
        truth.t,
        x_m,
        y_m,
        truth.theta_deg + dtheta,
        PoseStatus.MEASURED,
        True,
        square,
    )


def labels_rig() -> Rig:
    """A fisheye camera on a known mount, its crosshair where the robot origin projects."""
    camera = CameraModel(
        "fisheye",
        1920,
        1200,
        np.array([[600.0, 0, 959.5], [0, 600.0, 599.5], [0, 0, 1]]),
        np.array([0.03, -0.01, 0.002, -0.0005]),
    )
    mount = Mount((-0.17, 0.0, 0.22), tilt_deg=30.0)
    rig = Rig(camera, topdown_from_mount(mount), Crosshair("laser", None), mount)
    origin_px = rig.pixels_from_robot(np.zeros((1, 2)))[0]
    return Rig(
        camera, rig.topdown, Crosshair("laser", (float(origin_px[0]), float(origin_px[1]))), mount
    )


@dataclass
class SeededRun:
    run_id: int
    rig: Rig
    floor: FloorMap
    truth: dict[int, Pose]
    kept: list[int]

    def clicks(self, frame: int, **kwargs) -> Clicks:
        return true_clicks(mount_truth(self.truth[frame], rig=self.rig), floor=self.floor, **kwargs)

    def body(self, frame: int, annotator: str, **kwargs) -> dict:
        return {**self.clicks(frame).to_request(), "annotator": annotator, **kwargs}


def true_pose(k: int) -> Pose:
    return Pose(
        k, k * 0.12, 1.05 + 0.021 * k, 1.55 + 0.013 * k, 20.0 + 2.0 * k, PoseStatus.MEASURED, True
    )


def seed_run(
    client: TestClient, *, frames: int = FRAMES, keep_every: int = KEEP_EVERY
) -> SeededRun:
    """A finished run with rig, floor, estimates and kept frames, written as the server would."""
    app = client.app
    return seed_run_into(app.state.settings, app.state.engine, frames=frames, keep_every=keep_every)


def seed_run_into(
    settings: Settings, engine, *, frames: int = FRAMES, keep_every: int = KEEP_EVERY
) -> SeededRun:
    """``seed_run`` into the database and data dir of ``settings`` (a server may be running)."""
    rig, floor = labels_rig(), default_floor()
    truth = {k: true_pose(k) for k in range(frames)}
    estimates = [estimate_from(p, ESTIMATE_ERROR, floor=floor) for p in truth.values()]
    kept = list(range(0, frames, keep_every))
    grey = np.full((12, 16, 3), 128, np.uint8)  # a small stand-in: the clicks come from the rig
    run_id = store_finished_run(
        settings,
        engine,
        rig=rig,
        floor=floor,
        poses=estimates,
        kept={k: grey for k in kept},
        source="test",
        name="seeded",
    )
    return SeededRun(run_id, rig, floor, truth, kept)
