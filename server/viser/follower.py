"""The follower: keeps a ``TrajectoryScene`` in step with one run (live or replayed).

``ClientFollowers`` gives every connected browser its own ``RunFollower`` (its own
Run, Colour by and Time controls, and its own scene), so two browsers can follow
two runs.  One thread ticks them all at most ``1 / tick_s`` times a second (10 Hz):
new poses are appended as one batch per tick, so the message rate to browsers is
bounded whatever the localizer's frame rate.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from server.viser.data import LabelMark, RunData, RunSummary
from server.viser.geometry import STATUS_ORDER, STATUS_RGB
from server.viser.scene import TrajectoryScene

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- the follower
AUTO_CHOICE = "Newest running run"


@dataclass
class _FollowState:
    run: RunSummary | None = None
    replay_t_s: float | None = None  # slider value applied last (seconds from the run's first pose)
    reload_at: float | None = (
        None  # monotonic time at which to reload the whole history (re-anchoring)
    )
    revision: int = 0  # the data's revision of the run when it was loaded
    labels_at: float = 0.0
    runs_at: float = -1e9
    runs: list[RunSummary] = field(default_factory=list)
    labels: list[LabelMark] = field(default_factory=list)


class RunFollower:
    """Keeps a ``TrajectoryScene`` in step with one run: the GUI's choice, by default the newest running run.

    A live run's new poses are appended once per tick (``ClientFollowers.tick_s``, default
    0.1 s: at most 10 updates a second); a finished run is loaded whole and replayed
    with the time slider.  ``tick()`` does one step (``ClientFollowers`` ticks every client's
    follower on its thread; tests call it directly).
    """

    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        data: RunData,
        *,
        runs_refresh_s: float = 2.0,
        labels_refresh_s: float = 10.0,
        page_size: int = 20_000,
        reload_delay_s: float = 1.0,
    ) -> None:
        self.server = server
        self.data = data
        self.scene = TrajectoryScene(server)
        self.runs_refresh_s = runs_refresh_s
        self.labels_refresh_s = labels_refresh_s
        self.page_size = page_size
        self.reload_delay_s = (
            reload_delay_s  # > the recorder's flush interval: the revision is on disk by then
        )
        self.state = _FollowState()
        self._lock = threading.Lock()
        self._chosen: str = AUTO_CHOICE  # the GUI's run choice (an option string)
        self._colour_choice = "status"
        self._option_ids: dict[str, int] = {}
        self._build_gui()

    # ---- GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        # Docked to the right edge (not floating over the floor); no share button (labs are offline).
        gui.configure_theme(
            show_share_button=False, brand_color=(37, 99, 235), control_width="medium"
        )
        gui.main_panel.dock_right()
        gui.add_markdown("**GroundGazer** · trajectory on the floor grid")
        self.run_dropdown = gui.add_dropdown("Run", (AUTO_CHOICE,), initial_value=AUTO_CHOICE)
        self.colour_dropdown = gui.add_dropdown(
            "Colour by",
            ("status", "error"),
            initial_value="status",
            hint="error: needs labels for this run",
        )
        self.time_slider = gui.add_slider(
            "Time (s)",
            min=0.0,
            max=1.0,
            step=0.1,
            initial_value=1.0,
            disabled=True,
            hint="replay a finished run",
        )
        self.info = gui.add_markdown("Loading the run…")
        swatches = "".join(
            f'<span style="display:inline-flex;align-items:center;margin-right:10px">'
            f'<span style="width:10px;height:10px;border-radius:2px;margin-right:4px;background:rgb{rgb}"></span>{name}</span>'
            for name, rgb in STATUS_RGB.items()
        )
        gui.add_html(f'<div style="font-size:12px;line-height:1.8">{swatches}</div>')

        @self.run_dropdown.on_update
        def _(event: Any) -> None:
            if event.client is not None:  # a person chose; programmatic updates have no client
                with self._lock:
                    self._chosen = self.run_dropdown.value

        @self.colour_dropdown.on_update
        def _(event: Any) -> None:
            if event.client is not None:
                with self._lock:
                    self._colour_choice = self.colour_dropdown.value

    def _option(self, run: RunSummary) -> str:
        return f"{run.title} · {run.status}"

    def _update_run_options(self, runs: list[RunSummary]) -> None:
        options = [AUTO_CHOICE] + [self._option(r) for r in runs]
        with self._lock:
            chosen_id = self._option_ids.get(self._chosen)
            self._option_ids = {self._option(r): r.id for r in runs}
            if chosen_id is not None:  # keep the person's choice when its status text changes
                self._chosen = next(
                    (o for o, i in self._option_ids.items() if i == chosen_id), AUTO_CHOICE
                )
            chosen = self._chosen
        if tuple(options) != tuple(self.run_dropdown.options):
            self.run_dropdown.options = options
        if self.run_dropdown.value != chosen:
            self.run_dropdown.value = chosen  # type: ignore[misc]  # viser types the setter on a generic base

    # ---- one step
    def choose(self, choice: str | int | None) -> None:
        """Follow a run by id (None: the newest running run), as if chosen in the GUI."""
        with self._lock:
            if choice is None:
                self._chosen = AUTO_CHOICE
            elif isinstance(choice, int):
                self._chosen = next(
                    (o for o, i in self._option_ids.items() if i == choice), f"#{choice}"
                )
                self._option_ids.setdefault(self._chosen, choice)
            else:
                self._chosen = choice

    def tick(self) -> None:
        now = time.monotonic()
        state = self.state
        if now - state.runs_at >= self.runs_refresh_s:
            state.runs = self.data.list_runs()
            state.runs_at = now
            self._update_run_options(state.runs)
        target = self._target_run(state.runs)
        if target is None:
            return
        current = state.run
        if current is None or target.id != current.id:
            self._load(target)
        elif state.reload_at is None and (
            self.data.revision(target.id) != state.revision
            or target.anchored_at_frame != current.anchored_at_frame
        ):
            # The stored history was revised (re-anchored): reload it once the recorder has flushed.
            state.reload_at = now + self.reload_delay_s
        if state.reload_at is not None and now >= state.reload_at:
            self._load(target)
        state.run = target
        self._apply_colour_choice()
        if now - state.labels_at >= self.labels_refresh_s:
            state.labels_at = now
            self._refresh_labels(target.id)
        if target.running:
            self._follow_live(target)
        else:
            self._replay(target)

    def _target_run(self, runs: list[RunSummary]) -> RunSummary | None:
        with self._lock:
            chosen = self._chosen
            chosen_id = self._option_ids.get(chosen)
        if chosen != AUTO_CHOICE and chosen_id is not None:
            found = next((r for r in runs if r.id == chosen_id), None)
            if found is not None:
                return found
        running = [r for r in runs if r.running]
        if running:
            return running[0]
        # Nothing is running: keep showing the run we have (e.g. the one that just finished), else the newest.
        if self.state.run is not None:
            return next((r for r in runs if r.id == self.state.run.id), runs[0] if runs else None)
        return runs[0] if runs else None

    def _load(self, run: RunSummary) -> None:
        state = self.state
        state.reload_at = None
        state.revision = self.data.revision(run.id)
        state.labels = []
        state.replay_t_s = None
        state.labels_at = 0.0
        floor = self.data.floor(run.id)
        if floor is not None:
            self.scene.show_floor(floor)
        self.scene.show_rig(self.data.rig(run.id))
        self.scene.clear_trajectory()
        while True:
            page = self.data.poses(
                run.id, after_frame=self.scene.track.last_frame, limit=self.page_size
            )
            self.scene.append_poses(page)
            if len(page) < self.page_size:
                break
        self.scene.render_trajectory()
        self.scene.show_robot(self.scene.robot_pose_at(len(self.scene.track)))
        log.info("viser: showing run %s (%d poses)", run.id, len(self.scene.track))

    def _follow_live(self, run: RunSummary) -> None:
        new = self.data.poses(run.id, after_frame=self.scene.track.last_frame, limit=self.page_size)
        if new:
            self.scene.append_poses(new)
            self.scene.render_trajectory()
            self.scene.show_robot(self.scene.robot_pose_at(len(self.scene.track)))
        self.time_slider.disabled = True
        duration = self._duration_s()
        if duration - self.time_slider.max > 1.0 or self.time_slider.max > duration + 1e-9:
            self._set_slider(duration)
        self._show_info(run, len(self.scene.track))

    def _replay(self, run: RunSummary) -> None:
        duration = self._duration_s()
        if self.time_slider.disabled or abs(self.time_slider.max - duration) > 1e-6:
            self.time_slider.disabled = False
            self._set_slider(duration)
            self.state.replay_t_s = None
        value = float(self.time_slider.value)
        if self.state.replay_t_s is not None and value == self.state.replay_t_s:
            return
        self.state.replay_t_s = value
        track = self.scene.track
        upto = (
            int(np.searchsorted(track.t, track.t[0] + value + 1e-9, side="right"))
            if len(track)
            else 0
        )
        self.scene.render_trajectory(upto)
        self.scene.show_robot(self.scene.robot_pose_at(upto))
        self._show_info(run, upto)

    def _set_slider(self, duration: float) -> None:
        top = max(duration, 0.1)
        self.time_slider.step = 0.1 if top > 1.0 else 0.01
        self.time_slider.max = top
        self.time_slider.value = top  # type: ignore[misc]  # viser types the setter on a generic base

    def _duration_s(self) -> float:
        t = self.scene.track.t
        return float(t[-1] - t[0]) if len(t) else 0.0

    def _apply_colour_choice(self) -> None:
        with self._lock:
            mode = self._colour_choice
        if mode != self.scene.colour_by:
            self.scene.set_colour_mode(mode)

    def _refresh_labels(self, run_id: int) -> None:
        marks = self.data.labels(run_id)
        if marks == self.state.labels:
            return
        self.state.labels = marks
        self.scene.show_labels(marks)
        frames, errors = self.scene.label_errors_mm(marks)
        if len(frames):
            self.scene.set_errors(frames, errors)

    def _show_info(self, run: RunSummary, upto: int) -> None:
        pose = self.scene.robot_pose_at(upto)
        if pose is None or not pose.has_pose:
            where = "no pose yet"
        else:
            x_mm, y_mm = 1000 * (pose.x_m or 0.0), 1000 * (pose.y_m or 0.0)
            where = f"x {x_mm:.1f} mm · y {y_mm:.1f} mm · θ {pose.theta_deg or 0.0:.2f}°"
        status = STATUS_ORDER[self.scene.track.status[upto - 1]] if upto else "—"
        mode = "live" if run.running else "replay"
        text = f"**{run.title}** ({mode}, {run.status})  \n{upto} frames · last {status}  \n{where}"
        if self.info.content != text:
            self.info.content = text


class ClientFollowers:
    """A ``RunFollower`` per connected viser client, made when it connects (with its own GUI and
    scene) and dropped when it leaves; one thread ticks them all.  ``add(target)`` makes one for
    any target by hand (a ``ViserServer``: a view shared by every client; tests)."""

    def __init__(
        self,
        server: viser.ViserServer,
        data: RunData,
        *,
        tick_s: float = 0.1,
        **follower_options: Any,
    ) -> None:
        self.server = server
        self.data = data
        self.follower_options = follower_options
        self.tick_s = tick_s
        self._followers: dict[Any, RunFollower] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def add(self, target: Any, *, key: Any = None) -> RunFollower:
        follower = RunFollower(target, self.data, **self.follower_options)
        with self._lock:
            self._followers[id(target) if key is None else key] = follower
        return follower

    def _connect(self, client: viser.ClientHandle) -> None:
        self.add(client, key=client.client_id)
        log.info("viser: client %s connected", client.client_id)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._followers.pop(client.client_id, None)

    @property
    def followers(self) -> list[RunFollower]:
        with self._lock:
            return list(self._followers.values())

    def tick(self) -> None:
        for follower in self.followers:
            try:
                follower.tick()
            except Exception:  # one client's view must not stop the others
                log.exception("viser follower: update failed")

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="viser-followers", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _loop(self) -> None:
        while not self._stop.is_set():
            began = time.monotonic()
            self.tick()
            self._stop.wait(max(0.0, self.tick_s - (time.monotonic() - began)))
