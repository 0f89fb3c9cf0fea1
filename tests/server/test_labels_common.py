"""Shared set-up for the label and score tests: a finished run seeded straight into the database.

The run has a known rig (camera + mount, so exact clicks follow by
projection: ``labeler.synthetic.mount_truth``), a default floor, a pose row
for every frame (the "estimate": truth plus a known error) and kept frames
every ``KEEP_EVERY`` frames.  No localizer or simulator runs, so these tests
stay fast.  (No tests in this module.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap, default_floor, save_floor
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Crosshair, Mount, Rig, save_rig, topdown_from_mount
from labeler.synthetic import Clicks, mount_truth, true_clicks
from server import crud
from server.app import create_app
from server.models import FrameRecord, RunStatus
from server.settings import Settings

FRAMES = 40
KEEP_EVERY = 5
# The estimate's error on every frame: +0.8 mm in x, -0.4 mm in y, +0.25 deg.
ESTIMATE_ERROR = (0.0008, -0.0004, 0.25)


def test_rig() -> Rig:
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


test_rig.__test__ = False  # type: ignore[attr-defined]  # a helper, not a test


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
    settings: Settings = app.state.settings
    rig, floor = test_rig(), default_floor()
    with Session(app.state.engine) as session:
        run = crud.create_run(session, source="test", name="seeded", status=RunStatus.FINISHED)
        run_id = int(run.id)
        run_dir = settings.run_dir(run_id)
        (run_dir / "frames").mkdir(parents=True)
        save_rig(rig, run_dir / "rig.yaml")
        save_floor(floor, run_dir / "floor.yaml")
        crud.update_run(
            session,
            run_id=run_id,
            rig_path=f"runs/{run_id}/rig.yaml",
            floor_path=f"runs/{run_id}/floor.yaml",
        )
        truth = {k: true_pose(k) for k in range(frames)}
        dx, dy, dtheta = ESTIMATE_ERROR
        estimates = [
            Pose(
                k,
                p.t,
                p.x_m + dx,
                p.y_m + dy,
                p.theta_deg + dtheta,
                PoseStatus.MEASURED,
                True,
                floor.square_of(np.array([p.x_m + dx, p.y_m + dy])),
            )
            for k, p in truth.items()
        ]
        crud.insert_poses(session, run_id=run_id, poses=estimates)
        ok, jpeg = cv2.imencode(".jpg", np.full((12, 16, 3), 128, np.uint8))
        assert ok
        kept = list(range(0, frames, keep_every))
        records = []
        for k in kept:
            relative = Path("runs") / str(run_id) / "frames" / f"{k:06d}.jpg"
            (settings.data_dir / relative).write_bytes(jpeg.tobytes())
            records.append(
                FrameRecord(
                    run_id=run_id,
                    frame=k,
                    t=truth[k].t,
                    width=1920,
                    height=1200,
                    path=str(relative),
                    reason="every_n",
                )
            )
        crud.add_frame_records(session, records=records)
        crud.update_run(session, run_id=run_id, frames=frames, poses=frames, kept_frames=len(kept))
    return SeededRun(run_id, rig, floor, truth, kept)


@pytest.fixture
def make_client(tmp_path):
    """``make_client(**settings)`` -> an entered TestClient on a fresh data dir (closed at the end)."""
    clients = []

    def make(**overrides) -> TestClient:
        settings = Settings(
            data_dir=tmp_path / f"data{len(clients)}", viser_enabled=False, **overrides
        )
        client = TestClient(create_app(settings))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in reversed(clients):
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


@pytest.fixture
def seeded(client) -> SeededRun:
    return seed_run(client)
