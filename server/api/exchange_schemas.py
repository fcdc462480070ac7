"""Response models of the data-exchange operations: run trajectories and bag imports.

Units are SI; `t_s` is the runtime's clock (simulated time on the simulator). A value that
does not exist for a step (no ground truth off the simulator, no peak recorded) is null.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from server.services.exchange.bag_import import ImportResult
from server.services.exchange.trajectory import RunTrajectory


class PosePublic(BaseModel):
    x_m: float | None
    y_m: float | None
    theta_rad: float | None


class EstimatePublic(PosePublic):
    """The navigator's estimate: route distance, θδ and the pose they imply on the taught
    path (in the trajectory's `frame`)."""

    distance_m: float
    theta_delta_rad: float | None


class CommandPublic(BaseModel):
    """The navigator's command and what was sent after the speed schedule and limits."""

    v_mps: float
    omega_radps: float
    sent_v_mps: float
    sent_omega_radps: float


class TrajectorySample(BaseModel):
    seq: int
    t_s: float
    distance_m: float
    progress: float
    estimate: EstimatePublic
    odometry: PosePublic
    command: CommandPublic
    peak: float | None = Field(description="best ICC peak score of the step (1 = identical)")
    localisation_ok: bool
    truth: PosePublic | None = Field(description="simulator ground truth (world frame)")
    lateral_cm: float | None = Field(description="signed offset from the true taught path, +left")


class TrajectoryStop(BaseModel):
    t_s: float
    distance_m: float
    state: str
    code: str
    reason: str


class TrajectoryPublic(BaseModel):
    """A recorded run, step by step, with the taught path it is drawn over."""

    run_id: int
    route_id: int
    state: Literal["running", "completed", "stopped"]
    frame: Literal["world", "route"] = Field(
        description="frame of taught_xy, estimate and truth: world (simulator) or route "
        "(the teaching odometry)"
    )
    taught_xy: list[tuple[float, float]]
    stops: list[TrajectoryStop]
    samples: list[TrajectorySample]

    @classmethod
    def from_trajectory(cls, t: RunTrajectory) -> TrajectoryPublic:
        samples = []
        for r in t.rows():
            truth: dict[str, Any] | None = None
            if r["truth_x_m"] is not None:
                truth = {
                    "x_m": r["truth_x_m"],
                    "y_m": r["truth_y_m"],
                    "theta_rad": r["truth_theta_rad"],
                }
            samples.append(
                TrajectorySample(
                    seq=r["seq"],
                    t_s=r["t_s"],
                    distance_m=r["distance_m"],
                    progress=r["progress"],
                    estimate=EstimatePublic(
                        distance_m=r["distance_m"],
                        theta_delta_rad=r["theta_delta_rad"],
                        x_m=r["estimate_x_m"],
                        y_m=r["estimate_y_m"],
                        theta_rad=r["estimate_theta_rad"],
                    ),
                    odometry=PosePublic(
                        x_m=r["odom_x_m"], y_m=r["odom_y_m"], theta_rad=r["odom_theta_rad"]
                    ),
                    command=CommandPublic(
                        v_mps=r["cmd_v_mps"],
                        omega_radps=r["cmd_omega_radps"],
                        sent_v_mps=r["sent_v_mps"],
                        sent_omega_radps=r["sent_omega_radps"],
                    ),
                    peak=r["peak"],
                    localisation_ok=r["localisation_ok"],
                    truth=None if truth is None else PosePublic(**truth),
                    lateral_cm=r["lateral_cm"],
                )
            )
        return cls(
            run_id=t.run.id,
            route_id=t.run.route_id,
            state=t.run.state,  # type: ignore[arg-type]
            frame=t.frame,
            taught_xy=[(float(x), float(y)) for x, y in t.taught_xy],
            stops=[TrajectoryStop(**s) for s in t.stops()],
            samples=samples,
        )


class ImportPublic(BaseModel):
    """The route an import made."""

    route_id: int
    frames: int
    length_m: float
    images_read: int
    images_outside_odometry: int = Field(description="images with no odometry around them")
    format: str = Field(description="rosbag1, rosbag2 or mcap")

    @classmethod
    def from_result(cls, r: ImportResult) -> ImportPublic:
        return cls(
            route_id=r.route_id,
            frames=r.frames,
            length_m=r.length_m,
            images_read=r.images_read,
            images_outside_odometry=r.images_outside_odometry,
            format=r.format,
        )
