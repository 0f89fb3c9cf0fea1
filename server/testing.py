"""Small, fast stand-ins for the localizer and frame sources, for tests and benchmarks.

``create_app(settings, localizer_factory=FakeLocalizer.factory(), source_factory=fake_source_factory)``
gives a server whose runs need no simulator rendering or vision:

- source ``fake:N`` : N recorded 64x48 frames (t = k / 10 s), processed as fast as possible;
  ``fake:N:unreadable=3,7`` makes frames 3 and 7 unreadable.
- source ``fakelive:N:HZ`` : a live source producing N frames at HZ (0 = forever).
- any other spec goes to ``groundgazer.sources.open_source``.

``FakeLocalizer`` returns a known pose per frame: x = 1 + 0.01 k m, y = 2 - 0.005 k m,
theta = wrap(3 k) deg, status measured, unanchored before ``anchor_at`` (then the first
frame at or after ``anchor_at`` carries ``anchor_correction``), ``delay_s`` of pretend work.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2, wrap_deg
from groundgazer.localize.result import FrameResult
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Rig
from groundgazer.sources import FrameSource, SourceFrame, open_source

FAKE_FPS = 10.0
FAKE_CORRECTION = SE2((0.5, -0.25), 90.0)


def fake_pose(frame: int, t: float, *, anchored: bool = True) -> Pose:
    """The pose FakeLocalizer gives frame ``frame`` (before any anchor correction)."""
    x_m, y_m = 1.0 + 0.01 * frame, 2.0 - 0.005 * frame
    return Pose(
        frame,
        t,
        x_m,
        y_m,
        float(wrap_deg(3.0 * frame)),
        PoseStatus.MEASURED,
        anchored,
        (int(x_m * 6), int(y_m * 6)),
        0.05,  # one-sigma errors, as the real localizer reports them
        0.04,
        0.01,
    )


class FakeLocalizer:
    def __init__(
        self,
        rig: Rig | None = None,
        floor: FloorMap | None = None,
        *,
        anchor_at: int | None = None,
        delay_s: float = 0.0,
    ):
        self.rig, self.floor = rig, floor
        self.anchor_at = anchor_at
        self._anchored = False
        self.delay_s = delay_s
        self.calls = 0

    @classmethod
    def factory(cls, **kwargs):
        """A ``localizer_factory`` for ``create_app``."""
        return lambda rig, floor: cls(rig, floor, **kwargs)

    def process(self, image: np.ndarray | None, *, t: float, frame: int) -> FrameResult:
        self.calls += 1
        if self.delay_s:
            time.sleep(self.delay_s)
        if image is None:
            anchored = self.anchor_at is None or frame >= self.anchor_at
            return FrameResult(
                pose=Pose(frame, t, None, None, None, PoseStatus.UNREADABLE, anchored)
            )
        if self.anchor_at is None:
            return FrameResult(pose=fake_pose(frame, t))
        if frame < self.anchor_at:
            return FrameResult(pose=fake_pose(frame, t, anchored=False))
        pose = fake_pose(frame, t)
        correction = None if self._anchored else FAKE_CORRECTION
        self._anchored = True
        return FrameResult(pose=pose, anchor_correction=correction)


class PidFileLocalizer(FakeLocalizer):
    """A FakeLocalizer that writes the id of the process it localizes in to ``pid_dir/<pid>``
    (so a test sees where a run's frames are localized) and whose poses carry the image's
    mean brightness in ``sigma_theta_deg`` (so a test sees the frame's pixels arrived)."""

    def __init__(self, rig: Rig | None = None, floor: FloorMap | None = None, *, pid_dir, **kw):
        super().__init__(rig, floor, **kw)
        self.pid_dir = pid_dir

    def process(self, image: np.ndarray | None, *, t: float, frame: int) -> FrameResult:
        import os
        from pathlib import Path

        (Path(self.pid_dir) / str(os.getpid())).write_text(str(os.getpid()))
        result = super().process(image, t=t, frame=frame)
        if image is None or not result.pose.has_pose:
            return result
        from dataclasses import replace

        return replace(result, pose=replace(result.pose, sigma_theta_deg=float(image.mean())))


class DiesOnFrame(FakeLocalizer):
    """A FakeLocalizer whose process kills itself with SIGKILL on frame ``die_at`` (every
    process built: a run with it loses its localizer every time it reaches that frame)."""

    def __init__(self, rig: Rig | None = None, floor: FloorMap | None = None, *, die_at: int):
        super().__init__(rig, floor)
        self.die_at = die_at

    def process(self, image: np.ndarray | None, *, t: float, frame: int) -> FrameResult:
        if frame >= self.die_at:
            import os
            import signal

            os.kill(os.getpid(), signal.SIGKILL)
        return super().process(image, t=t, frame=frame)


def fake_image(index: int, *, width: int = 64, height: int = 48) -> np.ndarray:
    rng = np.random.default_rng(index)
    return rng.integers(0, 255, size=(height, width, 3), dtype=np.uint8)


class FakeSource(FrameSource):
    """Synthetic frames; ``live`` ones are paced at ``fps``."""

    def __init__(
        self,
        count: int,
        *,
        live: bool = False,
        fps: float = FAKE_FPS,
        unreadable: frozenset[int] = frozenset(),
    ):
        self.count = count
        self.live = live
        self.fps = fps
        self.unreadable = unreadable
        self.description = f"fake ({count or 'endless'} frames{', live' if live else ''})"
        self._stop = threading.Event()

    def frames(self) -> Iterator[SourceFrame]:
        fps = self.fps or FAKE_FPS
        period = 1.0 / fps if self.live else 0.0
        start = time.monotonic()
        index = 0
        while not self._stop.is_set() and (self.count == 0 or index < self.count):
            if period and self._stop.wait(max(0.0, start + index * period - time.monotonic())):
                return
            t = index / fps
            if index in self.unreadable:
                yield SourceFrame(index, t, None, f"frame {index}: unreadable (fake)")
            else:
                yield SourceFrame(index, t, fake_image(index))
            index += 1

    def close(self) -> None:
        self._stop.set()


class FakeCapture:
    """A ``cv2.VideoCapture`` stand-in: ``frames`` reads succeed, then the camera "drops" once."""

    def __init__(self, frames: int, *, period_s: float = 0.01):
        self.frames, self.period_s = frames, period_s
        self.reads = 0
        self.opened = True

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self.opened

    def get(self, _prop) -> float:
        return 0.0

    def read(self):
        time.sleep(self.period_s)
        self.reads += 1
        if self.reads == self.frames + 1:
            return False, None
        return True, fake_image(self.reads)

    def release(self) -> None:
        pass


def fake_camera(frames_before_drop: int) -> FrameSource:
    """``camera:0`` on a FakeCapture that drops after ``frames_before_drop`` frames and comes back."""
    from groundgazer.sources import CameraSource

    captures = [FakeCapture(frames_before_drop)]

    def open_capture(_index: int) -> FakeCapture:
        if len(captures) > 1 or captures[0].reads == 0:
            return captures[-1]
        captures.append(FakeCapture(10**9))
        return captures[-1]

    return CameraSource(0, reconnect_interval_s=0.05, open_capture=open_capture)  # type: ignore[arg-type]


def fake_source_factory(spec: str, **kwargs) -> FrameSource:
    """A ``source_factory`` for ``create_app``: ``fake:N[:unreadable=a,b]``, ``fakelive:N:HZ``,
    ``fakecam:N`` (a camera that drops after N frames and reconnects), else open_source."""
    parts = spec.split(":")
    if parts[0] == "fakecam":
        return fake_camera(int(parts[1]))
    if parts[0] == "fake":
        unreadable: frozenset[int] = frozenset()
        for option in parts[2:]:
            key, _, value = option.partition("=")
            if key == "unreadable":
                unreadable = frozenset(int(v) for v in value.split(",") if v)
        return FakeSource(int(parts[1]), unreadable=unreadable)
    if parts[0] == "fakelive":
        return FakeSource(
            int(parts[1]), live=True, fps=float(parts[2]) if len(parts) > 2 else FAKE_FPS
        )
    return open_source(spec, **kwargs)


def small_rig(*, width: int = 64, height: int = 48) -> Rig:
    """A small pinhole rig looking straight down from 0.2 m, with its top-down mapping."""
    from groundgazer.camera import CameraModel
    from groundgazer.rig import Mount, topdown_from_mount

    focal = 0.8 * width
    K = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1]])
    camera = CameraModel("pinhole", width, height, K, np.zeros(0))
    mount = Mount((0.0, 0.0, 0.2))
    return Rig(
        camera=camera,
        topdown=topdown_from_mount(mount, px_per_m=200.0, size_px=(64, 64)),
        mount=mount,
    )


def write_rig_and_floor(folder) -> tuple[str, str]:
    """Write ``small_rig()`` and ``default_floor()`` as rig.yaml / floor.yaml into ``folder``; their paths."""
    from pathlib import Path

    from groundgazer.floor import default_floor, save_floor
    from groundgazer.rig import save_rig

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    save_rig(small_rig(), folder / "rig.yaml")
    save_floor(default_floor(), folder / "floor.yaml")
    return str(folder / "rig.yaml"), str(folder / "floor.yaml")


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago."""
    import socket

    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


class ServerThread:
    """uvicorn serving ``app`` on ``host:port`` in a background thread (``with ServerThread(app) as url:``)."""

    def __init__(
        self, app, *, host: str = "127.0.0.1", port: int | None = None, log_level: str = "warning"
    ):
        import uvicorn

        self.host, self.port = host, port or free_port(host)
        self.server = uvicorn.Server(
            uvicorn.Config(app, host=self.host, port=self.port, log_level=log_level, lifespan="on")
        )
        self.thread = threading.Thread(target=self.server.run, name="gg-test-uvicorn", daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def __enter__(self) -> str:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self.url

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


def fake_app(
    data_dir,
    *,
    anchor_at: int | None = None,
    delay_s: float = 0.0,
    localizer_factory=None,
    source_factory=fake_source_factory,
    **settings,
):
    """``create_app`` with the fake localizer and sources, viser off, a fast flush interval.

    ``localizer_factory`` replaces ``FakeLocalizer.factory(anchor_at=, delay_s=)``,
    ``source_factory`` the fake sources (tests that add a source of their own).
    """
    from server.app import create_app
    from server.settings import Settings

    settings.setdefault("viser_enabled", False)
    settings.setdefault("pose_flush_interval_s", 0.05)
    return create_app(
        Settings(data_dir=data_dir, **settings),
        localizer_factory=localizer_factory
        or FakeLocalizer.factory(anchor_at=anchor_at, delay_s=delay_s),
        source_factory=source_factory,
    )


def wait_until(check, *, timeout_s: float = 20.0, what: str = "condition", poll_s: float = 0.05):
    """Call ``check()`` until it returns something truthy; that value (AssertionError after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while not (value := check()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)
    return value


def wait_for_status(
    client, run_id: int, statuses=("finished", "stopped", "failed"), *, timeout_s: float = 20.0
) -> dict:
    """Poll ``GET /api/runs/{id}`` (TestClient or httpx client) until the status is one of ``statuses``."""
    deadline = time.monotonic() + timeout_s
    while True:
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] in statuses:
            return run
        if time.monotonic() > deadline:
            raise TimeoutError(f"run {run_id} still {run['status']} after {timeout_s} s")
        time.sleep(0.05)
