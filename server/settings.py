"""Server settings (pydantic-settings, environment prefix ``GG_``).

Every field can be set from the environment (``GG_DATA_DIR=/data``,
``GG_API_TOKEN=secret``, ``GG_ALLOWED_ROOTS='["/data/videos"]'``) or passed
to ``Settings(...)`` directly (tests do that).  ``docs/server.md`` lists them
for users.

Data directory layout (``data_dir``)::

    groundgazer.db              SQLite (WAL): runs, poses, kept frames, events (+ labels)
    runs/<id>/rig.yaml          the rig the run used (copied at start: the run stays reproducible)
    runs/<id>/floor.yaml        the floor map the run used
    runs/<id>/frames/000123.jpg kept frames (see ``server.runner.FrameKeeper``)
    sim-cache/<key>/000123.jpg  rendered simulator frames, reused across runs and restarts
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Everything the server can be told; defaults suit a laptop on 127.0.0.1."""

    model_config = SettingsConfigDict(env_prefix="GG_", extra="ignore")

    data_dir: Path = Path("./groundgazer-data")
    host: str = "127.0.0.1"
    port: int = 8000

    viser_enabled: bool = True
    viser_port: int = 8081

    # Security: when set, every state-changing request needs ``Authorization: Bearer <token>``.
    api_token: str | None = None
    # When set, paths given as sources / rig / floor must lie inside one of these folders.
    allowed_roots: list[Path] | None = None
    max_upload_bytes: int = Field(default=8 * 1024 * 1024, gt=0)
    # Hardening (docs/server.md, "Security"): binding beyond loopback without a token needs
    # ``insecure``; browsers may change state only from the server's own origin or one listed
    # in ``allowed_origins``; at most ``max_active_runs`` run at once (429 beyond); a frame may
    # have at most ``max_frame_pixels`` pixels (and a pushed one at most 4x its run's camera).
    insecure: bool = False
    allowed_origins: list[str] = Field(default_factory=list)
    max_active_runs: int = Field(default=4, ge=1, le=1000)
    max_frame_pixels: int = Field(default=50_000_000, ge=1)

    # Recording
    keep_every_n_frames: int = Field(default=10, ge=1)
    pose_flush_interval_s: float = Field(default=0.5, gt=0)
    kept_jpeg_quality: int = Field(default=92, ge=10, le=100)

    # Live stream
    live_jpeg_max_hz: float = Field(
        default=5.0, gt=0
    )  # live.jpg is encoded at most this often per run
    live_jpeg_width: int = Field(
        default=960, ge=64
    )  # live.jpg is downscaled to this width (0 = full size)
    ws_queue_size: int = Field(
        default=256, ge=1
    )  # per WebSocket client; a slow client drops its oldest

    # Defaults for runs
    default_rig: Path | None = None
    default_floor: Path | None = None
    start_source: str | None = (
        None  # a run started with the server (``groundgazer serve --source``)
    )
    start_name: str | None = None

    # The ``sim`` source
    sim_preset: str = "paper"
    sim_seed: int = 0
    sim_frames: int = Field(default=240, ge=1)
    sim_loop: bool = True
    sim_cache: bool = (
        True  # render each drive once into data_dir/sim-cache, then loop at the simulator's fps
    )
    sim_overrides: dict[str, Any] = Field(
        default_factory=dict
    )  # SimConfig fields, e.g. {"image_size": [640, 400]}

    @property
    def db_path(self) -> Path:
        return self.data_dir / "groundgazer.db"

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"

    @property
    def sim_cache_dir(self) -> Path:
        return self.data_dir / "sim-cache"

    def run_dir(self, run_id: int) -> Path:
        """Folder of one run's files (rig, floor, kept frames)."""
        return self.runs_dir / str(run_id)
