"""Pydantic request, response and WebSocket models of the console API.

Kept apart from the services' frozen dataclasses (`server.services.models`); the `from_*`
constructors copy the same-named attributes and convert the rest. Units are SI unless a
field name says `_deg`; times ending in `_unix_s` are wall-clock UNIX seconds, other `_s`
times are the runtime's clock (simulated time on the simulator).
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, StrictBool, field_validator

from server.services.models import (
    ExperienceInfo,
    ReferenceSummary,
    RouteInfo,
    RunInfo,
    RuntimeStatus,
    TeachProgress,
    TeachSummary,
)

Mode = Literal["idle", "teaching", "repeating"]
RunState = Literal["running", "completed", "stopped"]
Method = Literal["zk", "matsumoto"]


class Message(BaseModel):
    """A plain acknowledgement."""

    detail: str


class ErrorBody(BaseModel):
    """Every 4xx/5xx body: `detail` is a sentence, or for 422 from validation the list of bad
    fields (`loc`, `msg`, `type`, `input`); `hint` says what to do where there is advice."""

    detail: str | list[dict[str, Any]]
    error: str | None = None
    hint: str | None = None


class RequestBody(BaseModel):
    """A request body: an unknown (e.g. misspelt) field is refused with a 422 that names it,
    never silently replaced by a default."""

    model_config = ConfigDict(extra="forbid")


#: SQLite's INTEGER range: larger ids cannot name a row (and would overflow the driver).
MAX_ID = 2**63 - 1
RecordId = Annotated[int, Field(ge=1, le=MAX_ID)]


# --------------------------------------------------------------------------- status


class RobotPublic(BaseModel):
    """The robot's latest state (odometry pose, not ground truth)."""

    x_m: float
    y_m: float
    theta_deg: float
    left_m: float
    right_m: float
    v_mps: float
    omega_radps: float
    battery_v: float
    motors_enabled: bool
    stalled: bool
    bumpers: int
    stamp_s: float


class StatusPublic(BaseModel):
    """`GET /api/status`: what the console is doing right now."""

    version: str
    hardware: Literal["sim", "p3at"]
    mode: Mode
    uptime_s: float
    robot: RobotPublic | dict[str, Any]
    link_ok: bool = False
    camera_fps: float = 0.0
    localisation_confidence: float | None = None
    last_stop_reason: str | None = None
    teleop_holder: str | None = None
    speed_limit_mps: float | None = None
    teaching_route_id: int | None = None
    active_run_id: int | None = None
    sim_time_s: float | None = None
    estop: bool = Field(False, description="the E-STOP is latched (POST /api/estop/release)")
    estop_reason: str | None = None
    viser_path: str | None = Field(
        None, description="path of the embedded live view (served on this port), or null"
    )
    token_required: bool = False

    @classmethod
    def from_runtime(cls, status: RuntimeStatus, **extra: Any) -> StatusPublic:
        robot: RobotPublic | dict[str, Any] = {}
        if status.robot is not None:
            r = status.robot
            robot = _from_attributes(RobotPublic, r, theta_deg=math.degrees(r.theta_rad))
        return _from_attributes(cls, status, robot=robot, **extra)


class SpeedLimit(RequestBody):
    """The autonomous and teleop speed cap (m/s)."""

    max_speed_mps: float = Field(gt=0.0, le=1.5, allow_inf_nan=False)


# --------------------------------------------------------------------------- teaching


class TeachStart(RequestBody):
    name: str = Field(min_length=1, max_length=80)

    @field_validator("name")
    @classmethod
    def _strip(cls, value: str) -> str:
        value = value.strip()
        if not value:
            raise ValueError("name must not be blank")
        return value


class TeachStarted(BaseModel):
    route_id: int


class TeachSummaryPublic(BaseModel):
    route_id: int
    length_m: float
    frames: int

    @classmethod
    def from_summary(cls, s: TeachSummary) -> TeachSummaryPublic:
        return _from_attributes(cls, s)


class TeachProgressPublic(BaseModel):
    """Live counters while teaching (`active` false and zeros otherwise)."""

    active: bool
    route_id: int | None = None
    name: str | None = None
    frames: int = 0
    length_m: float = 0.0
    elapsed_s: float = 0.0
    max_gap_m: float = 0.0

    @classmethod
    def from_progress(cls, p: TeachProgress | None) -> TeachProgressPublic:
        if p is None:
            return cls(active=False)
        return _from_attributes(cls, p, active=True)


# --------------------------------------------------------------------------- routes


class RoutePublic(BaseModel):
    """One taught route."""

    id: int
    name: str
    created_unix_s: float
    complete: bool
    frames: int
    length_m: float
    reference_set_id: int | None
    reference_count: int | None
    reference_bytes: int | None
    world: str | None = None
    thumbnail_url: str

    @classmethod
    def from_info(cls, r: RouteInfo) -> RoutePublic:
        return _from_attributes(cls, r, thumbnail_url=f"/api/routes/{r.id}/thumbnail.png")


class RouteRename(RequestBody):
    name: str = Field(min_length=1, max_length=80)

    @field_validator("name")
    @classmethod
    def _strip(cls, value: str) -> str:
        value = value.strip()
        if not value:
            raise ValueError("name must not be blank")
        return value


class ReferenceRequest(RequestBody):
    """Reference selection parameters (paper defaults: 0.35 m, 5 deg). `mode` "adaptive"
    places a reference where the view has changed (`core.adaptive_selection`, issue 18;
    its own 0.1-1.05 m spacing replaces `max_separation_m`, `max_rotation_deg` holds)."""

    max_separation_m: float = Field(0.35, gt=0.0, le=20.0)
    max_rotation_deg: float = Field(5.0, gt=0.0, le=180.0)
    sharp_turn_threshold: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    mode: Literal["fixed", "adaptive"] = "fixed"


class ReferencePublic(BaseModel):
    route_id: int
    reference_set_id: int
    count: int
    bytes: int
    bytes_per_km: float
    length_m: float
    sharp_turns: int
    sharp_references: int
    mode: Literal["fixed", "adaptive"] = "fixed"
    params: dict[str, Any] = {}

    @classmethod
    def from_summary(cls, s: ReferenceSummary) -> ReferencePublic:
        return _from_attributes(cls, s, params=dict(s.params))


# --------------------------------------------------------------------------- runs


class RunCreate(RequestBody):
    route_id: RecordId
    method: Method = "zk"
    direction: Literal["forward", "reverse"] = Field(
        "forward",
        description="follow the route from the robot towards its end (forward) or back "
        "towards its start (reverse), driving forwards either way",
    )
    to_m: float | None = Field(
        None,
        ge=0.0,
        allow_inf_nan=False,
        description="stop at this distance along the route as taught (m) instead of at the "
        "end the run drives to; it must lie ahead of the robot",
    )
    experiences: StrictBool | list[RecordId] = Field(
        True,
        description="navigate with every experience of the route (true), the teaching alone "
        "(false) or these experience ids; a reverse run uses none",
    )


class RunStarted(BaseModel):
    """A run that started; `notice` says what the console did on the operator's behalf
    (e.g. picked references with the default parameters)."""

    run_id: int
    references_selected: bool = False
    notice: str | None = None
    start_distance_m: float | None = Field(
        None, description="where on the route the run started (m), from the localisation"
    )
    start_heading_deg: float | None = Field(
        None, description="the robot's heading relative to the route there (deg)"
    )
    direction: Literal["forward", "reverse"] = "forward"
    turn_deg: float = Field(
        0.0, description="the turn on the spot before setting off (deg, CCW positive; 0 none)"
    )


class RunPublic(BaseModel):
    """One autonomous run; `metrics` on the simulator has `lateral_cm`/`along_cm` =
    `{"max","avg","std"}`."""

    model_config = ConfigDict(json_schema_extra={"description": "an autonomous run"})

    id: int
    run_id: int
    route_id: int
    method: Method
    state: RunState
    progress: float = Field(ge=0.0, le=1.0)
    stop_reason: str | None
    stop_code: str | None
    metrics: dict[str, Any]
    started_unix_s: float
    frames: int
    condition: str | None = None
    direction: Literal["forward", "reverse"] = "forward"
    experiences: list[int] = Field(
        [], description="the ids of the experiences the run navigated with (the teaching aside)"
    )
    kept_as: int | None = Field(
        None, description="the id of the experience kept from this run, null if none"
    )

    @classmethod
    def from_info(cls, r: RunInfo) -> RunPublic:
        return _from_attributes(
            cls,
            r,
            run_id=r.id,
            progress=min(1.0, max(0.0, r.progress)),
            metrics=_jsonable(r.metrics),
            experiences=list(r.experiences),
        )


# --------------------------------------------------------------------------- experiences


class ExperienceCreate(RequestBody):
    run_id: RecordId = Field(description="a completed forward run of the route to keep")


class ExperiencePublic(BaseModel):
    """A kept experience of a route: one strip per reference of `reference_set_id`, cut from
    run `run_id`'s frames (null once that run is gone)."""

    id: int
    experience_id: int
    route_id: int
    run_id: int | None
    reference_set_id: int
    count: int
    bytes: int
    created_unix_s: float
    created: str = Field(description="when it was kept (UTC, ISO 8601)")
    condition: str | None = None

    @classmethod
    def from_info(cls, e: ExperienceInfo) -> ExperiencePublic:
        created = datetime.fromtimestamp(e.created_unix_s, UTC).isoformat(timespec="seconds")
        return _from_attributes(cls, e, experience_id=e.id, created=created)


# --------------------------------------------------------------------------- simulator


class SimReset(RequestBody):
    x_m: float = Field(0.0, allow_inf_nan=False)
    y_m: float = Field(0.0, allow_inf_nan=False)
    theta_deg: float = Field(0.0, allow_inf_nan=False)
    condition: str | None = Field(None, max_length=40)


class SimToRouteStart(RequestBody):
    route_id: RecordId


class SimTruth(BaseModel):
    x_m: float
    y_m: float
    theta_deg: float


# --------------------------------------------------------------------------- WebSockets


class TeleopCommand(BaseModel):
    """One `WS /ws/teleop` message from the client: velocities while a dead-man is held.

    `v` (m/s, forward +) and `w` (rad/s, CCW +) are clamped to the configured limits.
    `deadman` false (or both zero) means "stop". A `seq` not greater than the last one seen is
    ignored (out-of-order delivery).
    """

    model_config = ConfigDict(extra="ignore")

    v: float = Field(allow_inf_nan=False)
    w: float = Field(allow_inf_nan=False)
    seq: int | None = None
    deadman: bool = True


class TeleopTakeover(BaseModel):
    """`{"takeover": true}` on `WS /ws/teleop`: take teleop from whoever holds it."""

    model_config = ConfigDict(extra="forbid")

    takeover: Literal[True]


TeleopErrorCode = Literal["estop", "refused", "bad_command", "unavailable"]


class TeleopReply(BaseModel):
    """Server -> client on `WS /ws/teleop` (see `server.api.routes.ws`)."""

    type: Literal["hello", "ack", "busy", "error", "holder", "revoked", "estop", "estop_released"]
    client_id: str | None = None
    holder: str | None = None
    seq: int | None = None
    v: float | None = None
    w: float | None = None
    code: TeleopErrorCode | None = None
    detail: str | None = None
    reason: str | None = None
    estop: bool | None = None
    limits: dict[str, float] | None = None


_M = TypeVar("_M", bound=BaseModel)


def _from_attributes(model: type[_M], source: object, **override: Any) -> _M:
    """`model` from the same-named attributes of a service dataclass, plus `override`."""
    names = [name for name in model.model_fields if hasattr(source, name)]
    return model(**({name: getattr(source, name) for name in names} | override))


def _jsonable(value: Any) -> Any:
    """Plain JSON types from nested metrics (numpy scalars/arrays, tuples, NaN -> None)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
