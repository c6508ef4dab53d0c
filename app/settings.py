"""Service settings: PAMLAB_* environment variables, overridden by `pamlab serve` flags."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="PAMLAB_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    viser_port: int = Field(8080, ge=0, le=65535, description="0: no 3D view")
    database_url: str = "sqlite:///pamlab.db"
    admin_password: str | None = None
    secret_key: str | None = Field(
        None, description="token signing key; else from secret_key_file; else generated and kept in the database"
    )
    secret_key_file: Path | None = Field(None, description="file holding the signing key; created if missing")
    ssl_keyfile: Path | None = None
    ssl_certfile: Path | None = None
    behind_proxy: bool = Field(False, description="TLS ends at a reverse proxy in front of the service")
    token_minutes: int = Field(12 * 60, ge=1, le=7 * 24 * 60)
    control_rate_hz: float = Field(1000.0, ge=50.0, le=2000.0)
    driver: str = "sim"
    sim_seed: int = 0
    rest_angle_deg: float = Field(10.0, ge=0.0, le=30.0)
    realtime: bool = Field(True, description="SCHED_FIFO for the control loop where permitted")
    allowed_origins: list[str] = Field(default_factory=list, description="extra Origins allowed on the WebSocket")
    telemetry_flush_s: float = Field(0.1, gt=0.0, le=5.0)
    max_body_bytes: int = Field(64 * 1024, ge=1024)
