"""One validated `Settings` object for the whole server.

Sources, highest priority first: keyword arguments, environment variables with the
`RETRACE_` prefix (nested groups with `__`, e.g. `RETRACE_ROBOT__URL`), a TOML file
(`RETRACE_CONFIG=/path/retrace.toml`, default `./retrace.toml` when it exists), defaults.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field, field_validator, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

Hardware = Literal["sim", "p3at"]
#: Simulator presets (`server.sim.realism`).
RealismName = Literal["easy", "campus"]
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})


class RobotSettings(BaseModel):
    """The P3-AT serial link (used when `hardware = "p3at"`)."""

    url: str = "/dev/ttyUSB0"
    baud: int = 9600
    max_speed_mps: float = Field(default=0.75, gt=0, le=1.5)
    max_turn_rate_dps: float = Field(default=100.0, gt=0, le=300)


class CameraSettings(BaseModel):
    """Video source and the camera file (DESIGN section 2)."""

    source: str = "0"
    camera_file: Path | None = None
    max_frame_age_s: float = Field(default=0.5, gt=0)


class SimSettings(BaseModel):
    """The built-in simulator (used when `hardware = "sim"`)."""

    world: str = "campus"
    condition: str = "12:37-sunny"
    seed: int = 0
    realism: RealismName = Field(
        default="campus",
        description="how hard the simulated world and camera are (`server.sim.realism`): "
        "campus (the default) = terrain, camera effects and the lab's interior, "
        "easy = flat ground, a still camera and the lab closed",
    )


class ServerSettings(BaseModel):
    """Where the console listens, and who may use it."""

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    token: str | None = None
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="Host names the console answers to besides loopback and the bound address "
        "(e.g. the robot's DNS name); any other Host header is refused (DNS rebinding)",
    )
    api_rate_per_s: float = Field(
        default=40.0, gt=0.0, le=100_000.0, allow_inf_nan=False,
        description="/api requests per second each client address may make (429 beyond "
        "the burst); POST /api/estop is never limited",
    )
    api_burst: int = Field(
        default=80, ge=1, le=1_000_000,
        description="/api requests a client may make at once before the rate applies",
    )

    @property
    def is_loopback(self) -> bool:
        return self.host in LOOPBACK_HOSTS or self.host.startswith("127.")


class Settings(BaseSettings):
    """Everything the server needs to start."""

    model_config = SettingsConfigDict(
        env_prefix="RETRACE_",
        env_nested_delimiter="__",
        extra="forbid",
    )

    hardware: Hardware = "sim"
    routes_db: Path = Path("routes_db")
    nav_params_file: Path | None = None
    robot: RobotSettings = RobotSettings()
    camera: CameraSettings = CameraSettings()
    sim: SimSettings = SimSettings()
    server: ServerSettings = ServerSettings()

    @field_validator("routes_db")
    @classmethod
    def _expand_routes_db(cls, value: Path) -> Path:
        return value.expanduser()

    @model_validator(mode="after")
    def _p3at_needs_camera_file(self) -> Settings:
        if self.hardware == "p3at" and self.camera.camera_file is None:
            raise ValueError("hardware 'p3at' needs camera.camera_file (the camera TOML file)")
        return self

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        toml_path = config_file_path()
        if toml_path is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=toml_path))
        return tuple(sources)


def config_file_path() -> Path | None:
    """The TOML config file in force: `$RETRACE_CONFIG`, else `./retrace.toml` if present."""
    named = os.environ.get("RETRACE_CONFIG")
    if named:
        path = Path(named).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"RETRACE_CONFIG names {path}, which is not a file")
        return path
    default = Path("retrace.toml")
    return default if default.is_file() else None
