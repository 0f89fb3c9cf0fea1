"""A live run's backlog: a moment's stall of the localizer loses no frame, a localizer that
cannot keep up lags by at most ``GG_LIVE_BACKLOG_S``, and memory stays bounded."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from groundgazer.sources import SourceFrame
from server.active_run import FrameBacklog
from server.testing import FakeLocalizer, fake_app, wait_until, write_rig_and_floor


def frame(index: int, arrived: float) -> SourceFrame:
    return SourceFrame(index, index / 30, None, encoded=b"jpeg", arrived=arrived)


def test_frames_are_taken_oldest_first_and_none_is_dropped_within_the_wait() -> None:
    backlog = FrameBacklog(max_wait_s=0.25, max_frames=8)
    now = time.monotonic()
    for k in range(5):
        backlog.put(frame(k, now - 0.2 + 0.03 * k))  # the oldest waited 0.2 s
    assert [backlog.get().index for _ in range(5)] == [0, 1, 2, 3, 4]
    assert backlog.dropped == 0


def test_frames_that_waited_too_long_are_dropped_while_newer_ones_wait() -> None:
    backlog = FrameBacklog(max_wait_s=0.25, max_frames=8, grace_s=0.0)
    now = time.monotonic()
    backlog.put(frame(0, now - 0.5))
    backlog.put(frame(1, now - 0.4))
    backlog.put(frame(2, now - 0.1))
    assert backlog.get().index == 2  # 0 and 1 would lag the live view by 0.4-0.5 s
    assert backlog.dropped == 2
    backlog.put(frame(3, now - 5.0))  # alone: an old frame is still better than none
    assert backlog.get().index == 3


def test_at_most_max_frames_wait_and_a_zero_wait_keeps_only_the_newest() -> None:
    backlog = FrameBacklog(max_wait_s=10.0, max_frames=3)
    now = time.monotonic()
    for k in range(5):
        backlog.put(frame(k, now))
    assert backlog.dropped == 2
    assert backlog.get().index == 2
    newest = FrameBacklog(max_wait_s=0.0)
    for k in range(4):
        newest.put(frame(k, now - 1.0 + 0.1 * k))
    assert newest.get().index == 3 and newest.dropped == 3


def test_the_first_second_s_frames_are_caught_up_on_and_only_max_frames_wait() -> None:
    backlog = FrameBacklog(max_wait_s=0.1, max_frames=8, grace_s=1.0)
    now = time.monotonic()
    for k in range(5):  # the first frames, while the first one was localized for 0.2 s
        backlog.put(frame(k, now - 0.2 + 0.033 * k))
    assert [backlog.get().index for _ in range(5)] == [0, 1, 2, 3, 4]
    assert backlog.dropped == 0
    for k in range(5, 15):  # more than may wait: the oldest go, as always
        backlog.put(frame(k, now))
    assert backlog.dropped == 2 and backlog.get().index == 7
    # a frame arriving in the grace counts its wait from the grace's end
    assert backlog.stale_at(frame(20, now)) == pytest.approx(now - 0.2 + 1.0 + 0.1)
    # once it is over, the wait counts from a frame's arrival again
    late = FrameBacklog(max_wait_s=0.1, max_frames=8, grace_s=1.0)
    late.put(frame(0, now - 3.0))
    late.get()
    late.put(frame(1, now - 0.5))
    late.put(frame(2, now))
    assert late.get().index == 2 and late.dropped == 1
    late.restart_grace()  # a new localizer process: its first frames are slow again
    late.put(frame(3, now - 0.5))
    late.put(frame(4, now))
    assert late.get().index == 3 and late.dropped == 1
    # a mailbox (no wait) has no grace: always the newest frame
    assert FrameBacklog(max_wait_s=0.0).grace_s == 0.0


def test_a_closed_backlog_hands_on_what_waits_then_none_and_discard_counts() -> None:
    backlog = FrameBacklog()
    now = time.monotonic()
    backlog.put(frame(0, now))
    backlog.close()
    assert backlog.get().index == 0
    assert backlog.get() is None
    other = FrameBacklog()
    other.put(frame(0, now))
    other.put(frame(1, now))
    other.discard()
    assert other.dropped == 2
    waiting = threading.Thread(target=other.get)
    waiting.start()
    other.close()  # wakes a worker waiting for a frame
    waiting.join(5)
    assert not waiting.is_alive()


class StallsOnFirstFrame(FakeLocalizer):
    """A localizer whose first frame takes long (the real one's first marker search)."""

    def process(self, image, *, t, frame):
        if self.calls == 0:
            time.sleep(0.2)  # six frames come meanwhile: fewer than the 8 that may wait
        return super().process(image, t=t, frame=frame)


def test_a_push_run_whose_localizer_stalls_at_first_loses_no_frame(tmp_path) -> None:
    from fastapi.testclient import TestClient

    rig, floor = write_rig_and_floor(tmp_path)
    ok, jpeg = cv2.imencode(".jpg", np.full((48, 64, 3), 128, np.uint8))
    assert ok
    app = fake_app(
        tmp_path / "data",
        localizer_factory=StallsOnFirstFrame.factory(),
        live_backlog_s=2.0,  # (generous: a loaded test machine localizes unevenly)
        allowed_roots=[tmp_path],
    )
    with TestClient(app) as client:
        run = client.post("/api/runs", json={"source": "push", "rig": rig, "floor": floor})
        assert run.status_code == 201, run.text
        run_id = run.json()["id"]
        for k in range(12):  # 30 frames/s while the localizer is stuck in its first frame
            response = client.post(
                f"/api/push/{run_id}/frames", content=jpeg.tobytes(), params={"t": k / 30}
            )
            assert response.status_code == 202, response.text
            time.sleep(1 / 30)
        wait_until(
            lambda: client.get(f"/api/runs/{run_id}").json()["frames"] >= 12,
            what="every pushed frame localized",
        )
        stopped = client.post(f"/api/runs/{run_id}/stop").json()
        poses = client.get(f"/api/runs/{run_id}/poses", params={"limit": 100}).json()["data"]
    assert stopped["dropped"] == 0, stopped
    assert [p["frame"] for p in poses] == list(range(12))
