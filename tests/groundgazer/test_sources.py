"""Frame sources: folders, videos, pushed frames, the simulator with its frame cache."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from groundgazer.errors import SourceError
from groundgazer.sources import ImageFolderSource, PushSource, VideoFileSource, open_source


def image(k: int) -> np.ndarray:
    return np.random.default_rng(k).integers(0, 255, (24, 32, 3), dtype=np.uint8)


def test_folder_source_keeps_a_row_for_unreadable_files(tmp_path):
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"{k:03d}.png"), image(k))
    (tmp_path / "003.png").write_bytes(b"broken")
    frames = list(ImageFolderSource(tmp_path, fps=10).frames())
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert frames[1].t == pytest.approx(0.1)
    assert frames[3].image is None and "not a decodable image" in frames[3].error
    assert np.array_equal(frames[2].image, image(2))


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda p: p / "missing", "no such folder or file"),
        (lambda p: (p / "empty").mkdir() or p / "empty", "no images"),
        (lambda p: (p / "x.mp4").write_bytes(b"nope") and p / "x.mp4", "cannot open as a video"),
        (
            lambda p: cv2.imwrite(str(p / "one.png"), image(0)) and p / "one.png",
            "a single image is not a source",
        ),
    ],
)
def test_open_source_says_why_a_path_cannot_be_a_source(tmp_path, make, reason):
    with pytest.raises(SourceError, match=reason):
        open_source(str(make(tmp_path)))


def test_open_source_rejects_a_bad_camera_spec():
    with pytest.raises(SourceError, match="camera:N"):
        open_source("camera:front")


def test_video_source_reads_every_frame(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (32, 24))
    for k in range(6):
        writer.write(image(k))
    writer.release()
    source = VideoFileSource(path)
    frames = list(source.frames())
    assert len(frames) == 6 and frames[5].t == pytest.approx(1.0)
    assert source.fps == pytest.approx(5.0)


def test_push_source_is_bounded_and_drops_the_oldest():
    source = PushSource(max_queue=3)
    data = [cv2.imencode(".jpg", image(k))[1].tobytes() for k in range(5)]
    for k, payload in enumerate(data):
        frame = source.push(payload, t=float(k))
        assert frame.encoded == payload
    source.close()
    frames = list(source.frames())
    assert [f.index for f in frames] == [2, 3, 4] and source.dropped == 2
    assert source.push.__doc__
    with pytest.raises(SourceError, match="closed"):
        source.push(data[0])


def test_pushed_bytes_that_do_not_decode_become_an_unreadable_frame():
    source = PushSource()
    frame = source.push(b"\xff\xd8\xff garbage")
    assert frame.image is None and frame.error and frame.encoded is None


def test_a_push_source_that_does_not_decode_keeps_the_bytes_and_reads_only_the_header():
    source = PushSource()
    source.max_pixels = 32 * 24 * 4
    data = cv2.imencode(".jpg", image(0))[1].tobytes()
    kept = source.push(data, decode=False)
    assert kept.image is None and kept.left_encoded and kept.encoded == data
    assert kept.size == (32, 24) and kept.decoded(None) is not None
    cut = source.push(data[: data.index(b"\xff\xda")], decode=False)  # a header, no scan
    assert cut.left_encoded and cut.decoded(None) is None  # its consumer finds it unreadable
    bomb = bytearray(data)
    sof = bomb.index(b"\xff\xc0")
    bomb[sof + 5 : sof + 9] = (20000).to_bytes(2, "big") * 2  # declares 20000 x 20000 px
    refused = source.push(bytes(bomb), decode=False)
    assert refused.encoded is None and not refused.left_encoded and "20000x20000" in refused.error
    garbage = source.push(b"\xff\xd8\xff garbage", decode=False)
    assert garbage.encoded is None and "header" in garbage.error


sim = pytest.importorskip("groundgazer.sim")
SMALL = {"image_size": (640, 400), "supersampling": 1}


def test_simulator_source_renders_once_into_the_cache_and_loops(tmp_path):
    from groundgazer.sources import SimulatorSource

    source = SimulatorSource(
        frames=3, realtime=False, loop=True, cache_dir=tmp_path, overrides=SMALL
    )
    frames = []
    for frame in source.frames():
        frames.append(frame)
        if len(frames) == 7:
            break
    source.close()
    assert [f.index for f in frames] == list(range(7))
    assert [f.restart for f in frames] == [False, False, False, True, False, False, True]
    assert frames[4].t == pytest.approx(4 / source.fps)
    assert frames[0].encoded[:3] == b"\xff\xd8\xff"
    assert np.array_equal(frames[0].image, frames[3].image)  # the same cached JPEG
    assert len(list(tmp_path.glob("*/*.jpg"))) == 3
    truth = source.simulator.render(1).astype(np.float32)
    assert (
        np.abs(frames[1].image.astype(np.float32) - truth).mean() < 3.0
    )  # one q95 JPEG round trip

    again = SimulatorSource(
        frames=3, realtime=False, loop=False, cache_dir=tmp_path, overrides=SMALL
    )
    assert [f.index for f in again.frames()] == [0, 1, 2]  # a non-looping drive ends
    again.close()


def test_a_paced_simulator_can_be_stopped_while_waiting(tmp_path):
    from groundgazer.sources import SimulatorSource

    source = SimulatorSource(
        frames=2, realtime=True, speedup=0.01, cache_dir=tmp_path, overrides=SMALL
    )
    got = []
    thread = threading.Thread(target=lambda: got.extend(source.frames()), daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    source.close()  # the next frame is 12 s away at 1 % speed
    thread.join(5)
    assert not thread.is_alive() and len(got) == 1


DRAFTED = {"image_size": (1280, 800), "supersampling": 1}  # the smallest camera with drafts (1 Mpx)


def test_a_small_camera_gets_no_drafts(tmp_path):
    from groundgazer.sources import SimulatorSource

    source = SimulatorSource(
        frames=2, realtime=False, loop=False, cache_dir=tmp_path, drafts=True, overrides=SMALL
    )
    frames = list(source.frames())
    source.close()
    assert source.cache is not None and not source.cache.drafts
    assert all(frame.encoded is not None for frame in frames)


def test_a_cache_with_drafts_plays_them_until_the_full_frames_are_rendered(tmp_path, monkeypatch):
    from groundgazer.sources import SimFrameCache, SimulatorSource

    source = SimulatorSource(
        frames=3, realtime=False, loop=False, cache_dir=tmp_path, drafts=True, overrides=DRAFTED
    )
    first_lap = list(source.frames())
    cache = source.cache
    assert cache is not None and cache.drafts
    for frame in first_lap:  # drafts are enlarged to the camera's size; their bytes are not kept
        assert frame.image.shape == (800, 1280, 3) and frame.error is None
    assert any(frame.encoded is None for frame in first_lap), "the first lap should play drafts"
    deadline = time.monotonic() + 120
    while not cache.complete and cache.error is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert cache.complete, cache.error
    assert len(cache.draft_cpu_s) == 3 and len(cache.cpu_s) == 3
    source.close()

    # a later run on the same data dir finds the full frames: no draft at all
    monkeypatch.setattr(SimFrameCache, "_registry", {})  # as a new process would
    again = SimulatorSource(
        frames=3, realtime=False, loop=False, cache_dir=tmp_path, drafts=True, overrides=DRAFTED
    )
    replayed = list(again.frames())
    again.close()
    truth = again.simulator.render(1).astype(np.float32)
    assert all(frame.encoded is not None for frame in replayed)
    assert np.abs(replayed[1].image.astype(np.float32) - truth).mean() < 3.0
    assert again.cache is not None and again.cache.draft_cpu_s == []
