"""Server settings (pydantic-settings, environment prefix ``GG_``).

Every field can be set from the environment (``GG_DATA_DIR=/data``,
``GG_API_TOKEN=secret``, ``GG_ALLOWED_ROOTS='["/data/videos"]'``) or passed
to ``Settings(...)`` directly (tests do that).  ``docs/server.md`` lists them
for users.

Database: ``GG_DATABASE_URL`` unset means the SQLite file ``data_dir/groundgazer.db``
(one machine); a lab's shared server is ``postgresql+psycopg://USER:PASSWORD@HOST:5432/DB``
(``postgresql://`` and ``postgres://`` mean the same: psycopg 3 is the driver).

Data directory layout (``data_dir``)::

    groundgazer.db              SQLite (WAL): runs, poses, kept frames, events (+ labels),
                                unless ``database_url`` names another database
    runs/<id>/rig.yaml          the rig the run used (copied at start: the run stays reproducible)
    runs/<id>/floor.yaml        the floor map the run used
    runs/<id>/frames/000123.jpg kept frames (see ``server.runner.FrameKeeper``)
    sim-cache/<key>/000123.jpg  rendered simulator frames, reused across runs and restarts
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Everything the server can be told; defaults suit a laptop on 127.0.0.1."""

    # hide_input_in_errors: a refused value may hold a password (GG_DATABASE_URL) or the token
    model_config = SettingsConfigDict(env_prefix="GG_", extra="ignore", hide_input_in_errors=True)

    data_dir: Path = Path("./groundgazer-data")
    # None: the SQLite file ``db_path``; else a SQLAlchemy URL (sqlite:///PATH, postgresql+psycopg://...)
    database_url: str | None = None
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
    live_backlog_s: float = Field(
        default=0.1, ge=0, le=5
    )  # a live frame waits at most this long for the localizer (0: only the newest waits)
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
    # with sim_cache: play the first lap as half-resolution drafts (camera rate from the first
    # seconds) while the full frames are rendered behind them (groundgazer.sim.draft)
    sim_drafts: bool = True
    sim_overrides: dict[str, Any] = Field(
        default_factory=dict
    )  # SimConfig fields, e.g. {"image_size": [640, 400]}

    @field_validator("database_url")
    @classmethod
    def _known_database(cls, value: str | None) -> str | None:
        """Empty -> None; ``postgresql://`` / ``postgres://`` -> psycopg 3; other schemes refused.
        The reason names the scheme only: the URL may hold a password."""
        if value is None or not value.strip():
            return None
        value = value.strip()
        scheme, sep, rest = value.partition("://")
        if not sep:
            raise ValueError("expected a URL like postgresql+psycopg://USER:PASSWORD@HOST:5432/DB")
        if scheme in ("postgresql", "postgres", "postgresql+psycopg"):
            return f"postgresql+psycopg://{rest}"
        if scheme == "sqlite":
            return value
        raise ValueError(
            f"unsupported database {scheme!r}: expected postgresql+psycopg://... or sqlite:///PATH"
        )

    @property
    def db_path(self) -> Path:
        """The embedded SQLite file (used when ``database_url`` is None)."""
        return self.data_dir / "groundgazer.db"

    @property
    def db_url(self) -> str:
        """The database the server opens: ``database_url``, or the SQLite file ``db_path``."""
        return self.database_url or f"sqlite:///{self.db_path}"

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"

    @property
    def sim_cache_dir(self) -> Path:
        return self.data_dir / "sim-cache"

    def sim_source_options(self) -> dict[str, Any]:
        """``groundgazer.sources.open_source``'s options for ``sim`` sources (one place, so the
        demo's render-ahead opens the very frame cache its run reads).  JSON lists of
        ``GG_SIM_OVERRIDES`` become tuples, as SimConfig's fields are."""
        return {
            "sim_preset": self.sim_preset,
            "sim_seed": self.sim_seed,
            "sim_frames": self.sim_frames,
            "sim_loop": self.sim_loop,
            "sim_cache_dir": self.sim_cache_dir if self.sim_cache else None,
            "sim_drafts": self.sim_drafts,
            "sim_overrides": {
                key: tuple(value) if isinstance(value, list) else value
                for key, value in self.sim_overrides.items()
            },
        }

    def run_dir(self, run_id: int) -> Path:
        """Folder of one run's files (rig, floor, kept frames)."""
        return self.runs_dir / str(run_id)
