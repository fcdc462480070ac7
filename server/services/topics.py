"""The telemetry topics: one typed record per topic, and the one payload shape of each.

The control loop and the run publish these through `Telemetry.publish_message`; the
WebSocket fan-out (`server.api.routes.ws`) and the viser view read the payloads. Payloads
are JSON-friendly dicts, except the images (`(H, W) uint8` arrays) and the navigator's
`diagnostics` object inside "nav" (the live view draws its ICC curves and belief; the
WebSocket keeps its scalars).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D, Twist
from server.services.models import RunInfo, RuntimeStatus, TeachProgress


def _xy(pose: Pose2D | None) -> dict[str, float] | None:
    if pose is None:
        return None
    return {"x_m": pose.x_m, "y_m": pose.y_m, "theta_rad": pose.theta_rad}


def _twist(twist: Twist) -> dict[str, float]:
    return {"v_mps": twist.v_mps, "omega_radps": twist.omega_radps}


@dataclass(frozen=True, slots=True)
class StatusTopic:
    """"status": the runtime's status (`RuntimeStatus`, robot state nested)."""

    topic: ClassVar[str] = "status"
    status: RuntimeStatus

    def payload(self) -> dict[str, Any]:
        out = asdict(self.status)
        if self.status.robot is not None:
            out["robot"]["sonar_m"] = list(self.status.robot.sonar_m)
        return out


@dataclass(frozen=True, slots=True)
class PoseTopic:
    """"pose": runtime-clock time (s), the odometry pose and the true pose (simulator)."""

    topic: ClassVar[str] = "pose"
    t_s: float
    odom: Pose2D | None
    truth: Pose2D | None

    def payload(self) -> dict[str, Any]:
        return {"t_s": self.t_s, "odom": _xy(self.odom), "truth": _xy(self.truth)}


@dataclass(frozen=True, slots=True)
class PanoramaTopic:
    """"panorama": the newest unwarped panorama, `(H, W) uint8`."""

    topic: ClassVar[str] = "panorama"
    image: NDArray[np.uint8]

    def payload(self) -> NDArray[np.uint8]:
        return self.image


@dataclass(frozen=True, slots=True)
class NavTopic:
    """"nav": one navigator step of run `run_id` — its progress (0..1), along-route
    distance (m, on the route the navigator follows: a reverse run's from the taught end),
    the same on taught route `route_id`'s own axis (`taught_distance_m`, m: what the map
    places the robot by), verdicts, the navigator's command and the command sent after the
    speed schedule, and the step's diagnostics (`core.navigator.StepDiagnostics`)."""

    topic: ClassVar[str] = "nav"
    t_s: float
    run_id: int
    progress: float
    distance_m: float
    localisation_ok: bool
    at_end: bool
    command: Twist
    sent: Twist
    diagnostics: Any
    route_id: int | None = None
    taught_distance_m: float | None = None
    #: the stored ids of the navigator's experiences 1..E-1 (issue 18; 0 is the teaching)
    experiences: tuple[int, ...] = ()

    def payload(self) -> dict[str, Any]:
        return {
            "experiences": list(self.experiences),
            "t_s": self.t_s,
            "run_id": self.run_id,
            "route_id": self.route_id,
            "progress": self.progress,
            "distance_m": self.distance_m,
            "taught_distance_m": self.taught_distance_m,
            "localisation_ok": self.localisation_ok,
            "at_end": self.at_end,
            "command": _twist(self.command),
            "sent": _twist(self.sent),
            "diagnostics": self.diagnostics,
        }


@dataclass(frozen=True, slots=True)
class ReferencesTopic:
    """"references": the two reference strips the step compared, and their indices."""

    topic: ClassVar[str] = "references"
    a: NDArray[np.uint8]
    b: NDArray[np.uint8]
    index_a: int
    index_b: int

    def payload(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "index_a": self.index_a, "index_b": self.index_b}


@dataclass(frozen=True, slots=True)
class TeachTopic:
    """"teach": the live counters of the route being taught."""

    topic: ClassVar[str] = "teach"
    progress: TeachProgress

    def payload(self) -> dict[str, Any]:
        return asdict(self.progress)


@dataclass(frozen=True, slots=True)
class RunTopic:
    """"run": the run as `GET /api/runs/{id}` shows it, while running and when finished."""

    topic: ClassVar[str] = "run"
    run: RunInfo

    def payload(self) -> dict[str, Any]:
        return asdict(self.run)
