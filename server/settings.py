"""Server settings: one pydantic-settings class, every name carries its unit.

Values come from keyword arguments, then ``ENGINEBENCH_*`` environment variables, then
the defaults below.  :func:`server.app.create_app` takes a :class:`Settings`; nothing in
``server`` reads the environment anywhere else.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Every tunable of the server, bounded; units in the names."""

    model_config = SettingsConfigDict(env_prefix="ENGINEBENCH_", extra="ignore")

    data_dir: Path = Field(default=Path("./enginebench-data"), description="database and signal files live here")
    database_url: str = Field(default="", description="SQLAlchemy URL; empty = sqlite file data_dir/enginebench.sqlite3")
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)

    max_workers: int = Field(default=2, ge=1, le=64, description="simulation worker processes")
    max_queued_jobs: int = Field(default=100, ge=1, le=10_000, description="queued + running jobs accepted at once")
    job_time_limit_s: float = Field(default=900.0, gt=0.0, description="wall-clock limit of one job")
    job_max_realtime_factor: float = Field(
        default=0.0, ge=0.0, description="pace batch jobs to at most this many simulated s per wall s; 0 = unpaced"
    )
    max_run_duration_s: float = Field(default=600.0, gt=0.0, le=86_400.0, description="longest simulated run accepted")

    max_live_sessions: int = Field(default=4, ge=1, le=64, description="interactive sessions running at once")
    live_lease_s: float = Field(default=30.0, gt=0.0, description="a control lease expires unless renewed within this")
    live_tick_s: float = Field(default=0.05, gt=0.0, le=1.0, description="wall-clock period of the live pacing loop")
    live_unattended_stop_s: float = Field(
        default=30.0, ge=0.0, le=86_400.0,
        description="a live session stops once no client has held its control lease for this long (wall clock); 0 = never",
    )
    live_checkpoint_s: float = Field(
        default=15.0, gt=0.0, le=3600.0, description="a running live session's signals are saved this often (wall clock), so a crash keeps them"
    )

    stream_max_frame_rate_hz: float = Field(default=20.0, gt=0.0, le=100.0)
    stream_sample_rate_hz: float = Field(default=100.0, gt=0.0, le=1000.0, description="decimated rate of stream frames")
    stream_queue_frames: int = Field(default=64, ge=1, le=10_000, description="per-client queue length (oldest dropped)")
    stream_max_frame_age_s: float = Field(default=2.0, gt=0.0, description="frames older than this are dropped unsent")
    stream_send_timeout_s: float = Field(default=10.0, gt=0.0, description="a client blocked this long is closed")

    allowed_origins: list[str] = Field(
        default_factory=list,
        description="browser origins besides the server's own that may change state, e.g. a reverse proxy's (JSON list)",
    )
    max_body_bytes: int = Field(default=1_000_000, ge=1024, description="largest request body accepted")
    signals_default_max_points: int = Field(default=2000, ge=10, le=1_000_000)
    warm_up: bool = Field(default=True, description="compile the simulator in every worker at start-up")

    @property
    def resolved_database_url(self) -> str:
        """The database URL, defaulting to a sqlite file under :attr:`data_dir`."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'enginebench.sqlite3').resolve()}"

    @property
    def signals_dir(self) -> Path:
        """Directory of the per-run signal files."""
        return self.data_dir / "signals"
