"""Server settings: one pydantic-settings class, every name carries its unit.

Values come from keyword arguments, then ``ENGINEBENCH_*`` environment variables, then
the defaults below.  :func:`server.app.create_app` takes a :class:`Settings`; nothing in
``server`` reads the environment anywhere else.
"""

from __future__ import annotations

import ipaddress
import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class Settings(BaseSettings):
    """Every tunable of the server, bounded; units in the names."""

    model_config = SettingsConfigDict(env_prefix="ENGINEBENCH_", extra="ignore")

    data_dir: Path = Field(default=Path("./enginebench-data"), description="database and signal files live here")
    database_url: str = Field(
        default="",
        description="SQLAlchemy URL (sqlite:///... or postgresql+psycopg://...); empty = sqlite file data_dir/enginebench.sqlite3",
    )
    host: str = Field(default="127.0.0.1", description="address the server binds to")
    port: int = Field(default=8000, ge=0, le=65535, description="TCP port the server listens on")

    max_workers: int = Field(default=2, ge=1, le=64, description="simulation worker processes")
    api_threads: int = Field(
        default=1,
        ge=1,
        le=256,
        description=(
            "threads that run the API's blocking work (database queries, files) at once; more wait their turn. "
            "Each one more contends for the GIL with the event loop that parses requests and sends stream frames: "
            "under bench/bench_server.py's load 1 thread kept watchers at 20 frames/s, 2 at 9-18, 40 at 3"
        ),
    )
    dask_scheduler: str = Field(
        default="",
        description="address of a Dask scheduler (tcp://host:port) that runs sweep members; empty = the local worker pool",
    )
    replica_heartbeat_s: float = Field(default=2.0, gt=0.0, le=60.0, description="PostgreSQL replicas heartbeat this often")
    replica_dead_after_s: float = Field(
        default=10.0, gt=0.0, le=3600.0, description="a replica silent this long is dead: its active runs become interrupted"
    )
    replica_forward_timeout_s: float = Field(
        default=5.0, gt=0.0, le=60.0, description="a live-session request forwarded to the replica running it waits this long"
    )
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
        default=30.0,
        ge=0.0,
        le=86_400.0,
        description="a live session stops once no client has held its control lease for this long (wall clock); 0 = never",
    )
    rig_trip_speed_rpm: float = Field(
        default=6000.0,
        gt=0.0,
        le=10_000.0,
        description="rig overspeed trip [rpm]: a run or live command may lower it, never raise it",
    )
    rig_fuel_cut_speed_rpm: float = Field(
        default=6500.0, gt=0.0, le=10_000.0, description="rig fuel-cut speed [rpm], tighten only"
    )
    rig_dyno_current_a: float = Field(default=450.0, gt=0.0, le=5000.0, description="rig dyno current limit [A], tighten only")
    live_unload_interlock_torque_nm: float = Field(
        default=10.0,
        ge=0.0,
        le=1000.0,
        description="a command that unloads the dyno (off, or a load drop) above this absorbed torque needs confirm [Nm]",
    )
    live_unload_interlock_speed_rpm: float = Field(
        default=3000.0,
        ge=0.0,
        le=10_000.0,
        description="a command that unloads the dyno above this shaft speed needs confirm [rpm]",
    )
    live_checkpoint_s: float = Field(
        default=15.0,
        gt=0.0,
        le=3600.0,
        description="a running live session's signals are saved this often (wall clock), so a crash keeps them",
    )

    stream_max_frame_rate_hz: float = Field(
        default=20.0, gt=0.0, le=100.0, description="most stream frames per second to a client"
    )
    stream_sample_rate_hz: float = Field(default=100.0, gt=0.0, le=1000.0, description="decimated rate of stream frames")
    stream_queue_frames: int = Field(default=64, ge=1, le=10_000, description="per-client queue length (oldest dropped)")
    stream_max_frame_age_s: float = Field(default=2.0, gt=0.0, description="frames older than this are dropped unsent")
    stream_send_timeout_s: float = Field(default=10.0, gt=0.0, description="a client blocked this long is closed")
    stream_auth_check_s: float = Field(
        default=2.0,
        gt=0.0,
        le=60.0,
        description="an open stream's credentials are checked again this often: a revoked token or ended session closes it",
    )

    allowed_origins: list[str] = Field(
        default_factory=list,
        description="browser origins besides the server's own that may change state, e.g. a reverse proxy's (JSON list)",
    )
    max_body_bytes: int = Field(default=1_000_000, ge=1024, description="largest request body accepted")
    max_dataset_bytes: int = Field(
        default=200_000_000, ge=1024, le=10_000_000_000, description="largest dataset file accepted for upload"
    )
    dataset_max_samples: int = Field(
        default=20_000_000,
        ge=1000,
        le=2_000_000_000,
        description="most samples (rows x columns) an uploaded dataset may decode to, checked from the file's "
        "metadata before it is decoded (a small compressed file cannot fill the memory); 413 above",
    )
    signals_default_max_points: int = Field(
        default=2000, ge=10, le=1_000_000, description="points per channel of GET /signals when max_points is not given"
    )
    warm_up: bool = Field(default=True, description="compile the simulator in every worker at start-up")

    # --- hardening (issue 13) ---
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: ["127.0.0.1", "localhost", "::1"],
        description="Host header names served (DNS-rebinding defence; comma-separated or a JSON list; '*' = any)",
    )

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _hosts_list(cls, value: Any) -> Any:
        """``ENGINEBENCH_ALLOWED_HOSTS`` as ``a,b`` or as a JSON list (a bad JSON list names the variable)."""
        if not isinstance(value, str):
            return value
        if value.lstrip().startswith("["):
            try:
                return json.loads(value)
            except json.JSONDecodeError as exc:
                raise ValueError(f"not a JSON list of host names ({exc.msg}); or give them comma-separated") from None
        return [h.strip() for h in value.split(",") if h.strip()]

    signals_max_points: int = Field(default=20_000, ge=10, le=1_000_000, description="largest max_points of /signals")
    min_free_bytes: int = Field(default=50_000_000, ge=0, description="writes are refused (507) below this free space")
    worker_nice_count: int = Field(default=10, ge=0, le=19, description="CPU niceness added to the simulation workers")
    retry_after_s: int = Field(default=5, ge=1, le=3600, description="Retry-After of a 503 / 429")
    ws_max_connections: int = Field(default=200, ge=1, le=100_000, description="WebSocket streams open at once")
    ws_max_user_connections: int = Field(default=32, ge=1, le=10_000, description="WebSocket streams one user may hold")
    max_incomplete_connections: int = Field(
        default=100, ge=1, le=100_000, description="connections whose request headers are still incomplete"
    )
    max_header_bytes: int = Field(
        default=65_536,
        ge=1024,
        le=16_777_216,
        description="a request's line and headers together may be this long, else 431 and the connection closes [bytes]",
    )
    header_timeout_s: float = Field(
        default=10.0,
        gt=0.0,
        le=600.0,
        description="a request's headers must arrive within this, and its body may pause no longer than this",
    )
    # --- identity (issue 13) ---
    auth: Literal["auto", "on", "off"] = Field(
        default="auto", description="auto: required unless bound to a loopback address; off: one implicit local user"
    )
    trusted_proxy_ips: str = Field(
        default="",
        max_length=1000,
        description="comma-separated addresses of reverse proxies whose X-Forwarded-For and -Proto are believed "
        "(* for any); empty: none, so the client address (login throttle, audit) is the socket's",
    )
    cookie_secure: Literal["auto", "true", "false"] = Field(
        default="auto",
        description="Secure flag of the session cookies; auto: when the request is HTTPS (set true behind a TLS proxy)",
    )
    login_max_failed_attempts: int = Field(
        default=5, ge=1, le=1000, description="failed logins for one user name from one address per 5 min, then 429"
    )
    login_max_address_failed_attempts: int = Field(
        default=50, ge=1, le=100_000, description="failed logins from one address (any user name) per 5 min, then 429"
    )
    session_ttl_s: float = Field(default=12 * 3600.0, gt=0.0, le=30 * 86_400.0, description="a login lasts this long")
    quota_active_runs: int = Field(default=20, ge=1, le=10_000, description="queued + running runs per user")
    quota_live_sessions: int = Field(default=2, ge=1, le=64, description="live sessions running at once per user")
    quota_stored_bytes: int = Field(
        default=20_000_000_000,
        ge=0,
        description="bytes of run signal files plus dataset files one user may keep (deleted ones count until purged)",
    )
    max_connections: int = Field(
        default=2000, ge=10, le=1_000_000, description="open connections + tasks (uvicorn limit_concurrency)"
    )

    @property
    def binds_loopback(self) -> bool:
        """Whether :attr:`host` is a loopback address (or ``localhost``)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host.strip("[]")).is_loopback
        except ValueError:
            return False

    @property
    def auth_enabled(self) -> bool:
        """Whether callers must authenticate (see :attr:`auth`)."""
        return self.auth == "on" or (self.auth == "auto" and not self.binds_loopback)

    @property
    def resolved_database_url(self) -> str:
        """The database URL, defaulting to a sqlite file under :attr:`data_dir`."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'enginebench.sqlite3').resolve()}"

    @property
    def signals_dir(self) -> Path:
        """Directory of the per-run signal files."""
        return self.data_dir / "signals"

    @property
    def datasets_dir(self) -> Path:
        """Directory of the dataset files (and of uploads in progress)."""
        return self.data_dir / "datasets"
