"""Pydantic request and response models of the REST and WebSocket API."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel


class StatusPublic(BaseModel):
    version: str
    hardware: Literal["sim", "p3at"]
    mode: Literal["idle", "teaching", "repeating"]
    uptime_s: float
    robot: dict[str, object]
    last_stop_reason: str | None
