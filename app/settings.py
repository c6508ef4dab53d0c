"""Service settings: PAMLAB_* environment variables, overridden by `pamlab serve` flags."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PrivateAttr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="PAMLAB_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    viser_port: int = Field(8080, ge=0, le=65535, description="0: no 3D view")
    foxglove_port: int = Field(
        0, ge=0, le=65535, description="0: no Foxglove live; else its server's loopback port (app/foxglove_live.py)"
    )
    metrics_token: str | None = Field(
        None, min_length=16, description="bearer token for GET /metrics, taken from loopback only"
    )
    database_url: str = "sqlite:///pamlab.db"
    admin_password: str | None = None
    secret_key: str | None = Field(
        None, description="token signing key; else from secret_key_file; else generated and kept in the database"
    )
    secret_key_file: Path | None = Field(None, description="file holding the signing key; created if missing")
    ssl_keyfile: Path | None = None
    ssl_certfile: Path | None = None
    behind_proxy: bool = Field(False, description="TLS ends at a reverse proxy in front of the service")
    proxy_addresses: list[str] = Field(
        default_factory=lambda: ["127.0.0.1", "::1"],
        description="with behind_proxy: the proxy's addresses (or networks); every other peer is refused",
    )
    token_minutes: int = Field(12 * 60, ge=1, le=7 * 24 * 60)
    control_rate_hz: float | None = Field(
        None,
        ge=50.0,
        le=2000.0,
        description="default: the driver's (its capabilities: sim 1000 Hz, Modbus 500 Hz); above its maximum: refused",
    )
    driver: str = "sim"
    driver_modules: list[str] = Field(default_factory=list, description="modules that register more drivers")
    sim_seed: int = 0
    rest_angle_deg: float = Field(10.0, ge=0.0, le=30.0)
    realtime: bool = Field(True, description="SCHED_FIFO for the control loop where permitted")
    web_nice: int = Field(
        -10, ge=-20, le=19, description="niceness of the web process (the e-stop's path), where it may lower its own"
    )
    web_switch_interval_ms: float = Field(
        0.5,
        gt=0.0,
        le=100.0,
        description="how long a thread of the web process waits for the GIL before asking for it (Python: 5 ms)",
    )
    allowed_origins: list[str] = Field(default_factory=list, description="extra Origins allowed on the WebSocket")
    telemetry_flush_s: float = Field(0.1, gt=0.0, le=5.0)
    sim_plant: Literal["paper-sim", "rig-like", "hysteretic"] = Field(
        "paper-sim", description="plant preset of the simulated rig (pamcore.plant.PLANT_PRESETS)"
    )
    sim_plant_file: Path | None = Field(
        None, description="JSON overrides on sim_plant (docs/identification.md); checked when read"
    )
    _sim_plant_overrides: dict[str, Any] = PrivateAttr(default_factory=dict)
    sim_rig: str | None = Field(
        None,
        min_length=1,
        max_length=64,
        description="the simulated arm that outlives control processes; default: one per database",
    )
    heartbeat_timeout_s: float = Field(1.0, ge=0.05, le=10.0, description="web process silent this long: HOLD")
    presence_timeout_s: float = Field(2.0, ge=0.1, le=60.0, description="panel connection gone this long: HOLD")
    following_error_deg: float = Field(40.0, ge=1.0, le=90.0, description="|desired - angle| above this ...")
    following_error_s: float = Field(2.0, ge=0.01, le=10.0, description="... for longer than this: HOLD")
    max_speed_deg_s: float = Field(90.0, ge=5.0, le=500.0, description="measured joint speed above this: HOLD")
    stale_reads: int = Field(10, ge=1, le=1000, description="stale driver reads in a row: FAULT")
    max_body_bytes: int = Field(64 * 1024, ge=1024)
    start_timeout_s: float = Field(
        120.0, gt=0.0, le=3600.0, description="the control process reports ready within this, or the start fails"
    )

    @field_validator("proxy_addresses")
    @classmethod
    def _addresses(cls, value: list[str]) -> list[str]:
        for address in value:
            try:
                ipaddress.ip_network(address, strict=False)
            except ValueError:
                raise ValueError(f"{address!r} is not an IP address or network") from None
        return value

    @model_validator(mode="after")
    def _plant_file(self) -> Settings:
        # read and checked here, so that a bad file stops `pamlab serve` before anything starts
        if self.sim_plant_file is not None:
            from app.plant_file import PlantFileError, load_plant_file

            try:
                self._sim_plant_overrides = load_plant_file(self.sim_plant, self.sim_plant_file)[1]
            except PlantFileError as exc:
                raise ValueError(f"sim_plant_file: {exc.field}: {exc.reason}") from None
        return self

    def rate_hz(self) -> float:
        """The control rate: control_rate_hz, else the driver's default; refused (RateRefused, a ValueError)
        above what the driver declares it serves. Read from the driver's capabilities, no rig opened."""
        from app.control.drivers import check_rate, driver_capabilities

        capabilities = driver_capabilities(self.driver, self.driver_modules)
        rate = self.control_rate_hz if self.control_rate_hz is not None else capabilities.default_rate_hz
        check_rate(self.driver, rate, capabilities)
        return rate

    @property
    def sim_plant_overrides(self) -> dict[str, Any]:
        """The overrides of sim_plant_file ({} without one), as checked when the settings were read."""
        return dict(self._sim_plant_overrides)
