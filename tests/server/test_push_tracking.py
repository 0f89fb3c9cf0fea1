"""The live push path never stores a confidently wrong pose, however many frames it drops.

A robot pushes a simulated drive frame by frame with the frames' true times, faster than a
deliberately slow localizer keeps up with, so the push source drops frames (the gaps of a busy
machine; issue 9 measured poses kilometres off the floor marked ``tracked``).  Every stored pose
that claims a square (anchored, measured or tracked) must be within 2 mm of the truth and on the
floor; relative segments are revised once a marker anchors them.
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import lru_cache

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from groundgazer.floor import save_floor
from groundgazer.localize import Localizer
from groundgazer.rig import save_rig
from groundgazer.sim import Simulator, preset
from server.app import create_app
from server.settings import Settings
from server.testing import wait_until

FRAMES = 61


@lru_cache(maxsize=1)
def drive() -> tuple[Simulator, tuple[bytes, ...]]:
    """The demo's drive (paper, seed 0) at half size: cheap to render, the same motion."""
    sim = Simulator(
        replace(preset("paper"), image_size=(960, 600), supersampling=2), seed=0, frames=FRAMES
    )
    frames = []
    for k in range(FRAMES):
        ok, data = cv2.imencode(".jpg", sim.render(k), [cv2.IMWRITE_JPEG_QUALITY, 92])
        assert ok
        frames.append(data.tobytes())
    return sim, tuple(frames)


class SlowLocalizer(Localizer):
    """The real localizer, with a busy machine's extra latency per frame."""

    delay_s = 0.2  # more than the 0.12 s between pushed frames: the queue overflows

    def process(self, image, *, t=None, frame=None):
        time.sleep(self.delay_s)
        return super().process(image, t=t, frame=frame)


def inputs_and_settings(tmp_path, sim: Simulator, floor=None) -> tuple[dict, Settings]:
    """The push run's body (rig.yaml, floor.yaml written under ``tmp_path``) and the server's
    settings (fast flushes, no viser)."""
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    save_rig(sim.rig, inputs / "rig.yaml")
    save_floor(floor or sim.floor, inputs / "floor.yaml")
    body = {"source": "push", "rig": str(inputs / "rig.yaml"), "floor": str(inputs / "floor.yaml")}
    settings = Settings(
        data_dir=tmp_path / "data",
        viser_enabled=False,
        pose_flush_interval_s=0.05,
        allowed_roots=[tmp_path],
    )
    return body, settings


def start_push_run(client: TestClient, body: dict) -> int:
    run = client.post("/api/runs", json=body)
    assert run.status_code == 201, run.text
    return run.json()["id"]


def push(client: TestClient, run_id: int, sim: Simulator, frames, k: int) -> None:
    """Frame ``k`` with its true time, then the camera's frame interval."""
    response = client.post(
        f"/api/push/{run_id}/frames", content=frames[k], params={"t": round(k / sim.fps, 6)}
    )
    assert response.status_code == 202, response.text
    time.sleep(1.0 / sim.fps)


def handled(client: TestClient, run_id: int) -> int:
    """Frames localized or dropped so far."""
    run = client.get(f"/api/runs/{run_id}").json()
    return run["frames"] + run["dropped"]


def stored(client: TestClient, run_id: int) -> list[dict]:
    return client.get(f"/api/runs/{run_id}/poses", params={"limit": 1000}).json()["data"]


def assert_right_where_claimed(poses: list[dict], sim: Simulator, frame_of) -> int:
    """Every pose that claims a square (anchored, measured or tracked) within 2 mm of the truth
    of drive frame ``frame_of(pose)`` and on the floor; how many claim one."""
    width, height = sim.floor.size_m
    claiming = 0
    for pose in poses:
        if pose["x_m"] is None or not pose["anchored"]:
            continue
        if pose["status"] in ("measured", "tracked"):
            claiming += 1
            truth = sim.truth(frame_of(pose))
            error_mm = float(np.hypot(pose["x_m"] - truth.x_m, pose["y_m"] - truth.y_m) * 1000)
            assert error_mm < 2.0, (pose, error_mm)
            assert 0 <= pose["x_m"] <= width and 0 <= pose["y_m"] <= height, pose
    return claiming


@pytest.mark.parametrize("order", ["demo_lap", pytest.param("random_gaps", marks=pytest.mark.slow)])
def test_a_slow_localizer_that_drops_pushed_frames_never_stores_a_wrong_square(
    tmp_path, order: str
) -> None:
    sim, frames = drive()
    body, settings = inputs_and_settings(tmp_path, sim)
    if order == "demo_lap":  # the frames the demo's second lap processed (issue 9)
        sent = [0, 11, 13, 15, 16, 18, 19, 21, 22, 23, 24, 25, 26, 27, 28, 29, 31, 32, 33, 34,
                36, 37, 38, 39, 40, 42, 44, 45, 46, 47, 48, 49, 51, 52, 53, 55, 56, 57, 58, 59, 60]  # fmt: skip
    else:
        rng = np.random.default_rng(4)
        sent, k = [], 0
        while k < FRAMES:
            sent.append(k)
            k += int(rng.integers(1, 7))
    app = create_app(settings, localizer_factory=lambda rig, floor: SlowLocalizer(rig, floor))
    with TestClient(app) as client:
        run_id = start_push_run(client, body)
        for k in sent:  # pushed at the camera rate: the slow localizer falls behind
            push(client, run_id, sim, frames, k)
        wait_until(
            lambda: handled(client, run_id) >= len(sent),
            timeout_s=60,
            what="every pushed frame processed or dropped",
        )
        stopped = client.post(f"/api/runs/{run_id}/stop").json()
        poses = stored(client, run_id)
    assert stopped["dropped"] > 0, "the test needs frames dropped"
    times = {round(k / sim.fps, 6): k for k in sent}
    confident = assert_right_where_claimed(poses, sim, lambda pose: times[round(pose["t"], 6)])
    assert confident >= 0.7 * len(poses), (confident, len(poses), stopped)


def test_a_localizer_killed_mid_drive_leaves_every_stored_pose_right(tmp_path) -> None:
    # kill -9 of the run's real localizer process mid-drive: the new process starts a new
    # relative segment.  The floor map lists only the markers seen in frames 0-16 and 44-60,
    # so the new segment (frames 26-43) stays relative until frame 44's marker anchors it and
    # the server revises its stored poses.  That moves the new segment's poses alone: the poses
    # stored before the kill stay as they were, and every pose that claims a square, before and
    # after, is within 2 mm of the truth and on the floor.
    import os
    import signal

    sim, frames = drive()
    listed = {"GG:9,4", "GG:9,6", "GG:11,4", "GG:11,6", "GG:17,8", "GG:17,10", "GG:19,6", "GG:19,8"}
    floor = replace(sim.floor, markers=tuple(m for m in sim.floor.markers if m.payload in listed))
    body, settings = inputs_and_settings(tmp_path, sim, floor)
    kill_after, anchors_again = 25, 44
    with TestClient(create_app(settings)) as client:  # the real localizer, in its own process
        run_id = start_push_run(client, body)
        for k in range(kill_after):
            push(client, run_id, sim, frames, k)
        wait_until(
            lambda: handled(client, run_id) >= kill_after, timeout_s=60, what="frames 0-24 handled"
        )
        wait_until(
            lambda: (
                len(stored(client, run_id)) >= client.get(f"/api/runs/{run_id}").json()["frames"]
            )
        )
        before = stored(client, run_id)
        active = client.app.state.manager.active(run_id)  # type: ignore[attr-defined]
        os.kill(active.localizer.pid, signal.SIGKILL)
        relative_seen = []
        for k in range(kill_after, FRAMES):
            push(client, run_id, sim, frames, k)
            if k == anchors_again - 1:  # what the new segment stored before its marker
                wait_until(
                    lambda: handled(client, run_id) >= anchors_again, timeout_s=60, what="frame 43"
                )
                relative_seen = [
                    p for p in stored(client, run_id) if kill_after < p["frame"] < anchors_again
                ]
        wait_until(lambda: handled(client, run_id) >= FRAMES, timeout_s=90, what="every frame")
        client.post(f"/api/runs/{run_id}/stop")
        died = [
            e
            for e in client.get(f"/api/runs/{run_id}/events").json()["data"]
            if e["kind"] == "localizer_died"
        ]
        poses = stored(client, run_id)
    assert len(died) == 1, died
    assert sum(p["anchored"] for p in before) >= 0.9 * len(before), before
    assert relative_seen and not any(p["anchored"] for p in relative_seen), relative_seen
    by_frame = {p["frame"]: p for p in poses}
    for old in before:  # the new segment's anchoring did not move what came before it
        assert by_frame[old["frame"]] == old
    revised = [by_frame[p["frame"]] for p in relative_seen if p["x_m"] is not None]
    assert revised and all(p["anchored"] for p in revised), revised
    assert_right_where_claimed(poses, sim, lambda pose: pose["frame"])
