"""`MissionController`: missions from where the robot is to any place of the network.

`start` plans (`NetworkService.plan`: the robot localised on every route, best confidence
wins; Dijkstra over the map in both directions), stores the mission with its legs
(`server.store.network.NetworkTables`) and hands the legs to a `MissionRunner`, which drives
them as runs (every safety stop of a run applies; the E-STOP ends the mission). Its
progress is written to the store as it changes, so `get` answers from the store and a
mission survives a restart of the page. One mission at a time.

On the simulator the mission's `metrics` gain `goal_error_m`: the distance from where the
robot ended to the goal on the taught path (the teaching run's true pose at the goal's
along-route distance).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from core.types import Pose2D
from server.services.errors import Conflict, NotFound
from server.services.metrics import route_distances_m
from server.services.mission_runner import MissionProgress, MissionRunner, RunPort
from server.services.network import NetworkService, PlannedMission
from server.store import RecordNotFound, RouteStore
from server.store.network import LegRecord, MissionRecord, NetworkTables

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class MissionInfo:
    """A mission as the console shows it (see `MissionRecord`); `plan` its legs."""

    id: int
    state: str
    method: str
    goal_place_id: int | None
    goal_route_id: int
    goal_distance_m: float
    plan: tuple[LegRecord, ...]
    leg: int
    progress: float
    stop_reason: str | None
    metrics: dict[str, Any]

    @classmethod
    def from_record(cls, r: MissionRecord) -> MissionInfo:
        return cls(
            r.id, r.state, r.method, r.goal_place_id, r.goal_route_id, r.goal_distance_m,
            r.legs, r.leg, r.progress, r.stop_reason, r.metrics,
        )  # fmt: skip


class MissionController:
    """Missions (see the module docstring).

    Parameters
    ----------
    store, network:
        The route database and the network of its routes.
    port:
        Runs: localise, start, wait, stop (the runtime).
    truth:
        The simulator's true robot pose, or None on a real robot (no goal error then).
    """

    def __init__(
        self,
        store: RouteStore,
        network: NetworkService,
        port: RunPort,
        *,
        truth: Callable[[], Pose2D | None] = lambda: None,
    ) -> None:
        self.store = store
        self.network = network
        self.tables = NetworkTables(store)
        self._port = port
        self._truth = truth
        self._lock = threading.Lock()
        self._active: tuple[int, MissionRunner] | None = None

    # ------------------------------------------------------------------ commands
    def start(
        self,
        *,
        goal_place_id: int | None = None,
        goal: tuple[int, float] | None = None,
        method: Literal["zk", "matsumoto"] = "zk",
        turn_penalty_m: float | None = None,
    ) -> MissionInfo:
        """Plan from where the robot is to the goal and set off (`Conflict` when a mission
        is under way or no route leads there)."""
        with self._lock:
            if self._active is not None and self._active[1].progress.state == "running":
                raise Conflict(f"mission {self._active[0]} is under way: stop it first")
        planned = self.network.plan(
            goal_place_id=goal_place_id, goal=goal, turn_penalty_m=turn_penalty_m
        )
        legs = planned.plan.legs
        record = self.tables.create_mission(
            state="running",
            method=method,
            goal_route_id=planned.goal[0],
            goal_distance_m=planned.goal[1],
            goal_place_id=planned.goal_place_id,
            legs=[LegRecord(g.route_id, g.from_m, g.to_m, g.direction) for g in legs],
            info=_plan_info(planned),
        )
        if not legs:  # already at the goal
            self.tables.update_mission(record.id, state="completed", leg=0, progress=1.0,
                                       metrics=self._goal_metrics(record), ended=True)  # fmt: skip
            return self.get(record.id)
        mission_id = record.id

        def on_change(progress: MissionProgress) -> None:
            self._record(mission_id, progress)

        runner = MissionRunner(self._port, legs, method=method, on_change=on_change)
        with self._lock:
            self._active = (record.id, runner)
        runner.start()
        return self.get(record.id)

    def stop(self, mission_id: int) -> MissionInfo:
        """Stop mission `mission_id` (its run stops); an ended mission is returned as is."""
        with self._lock:
            active = self._active
        if active is not None and active[0] == mission_id:
            active[1].stop()
        return self.get(mission_id)

    def abort(self, reason: str) -> None:
        """No further leg of the active mission starts (the E-STOP: never blocks; its run
        is stopped by the E-STOP itself)."""
        with self._lock:
            active = self._active
        if active is not None:
            active[1].request_stop(reason)

    def wait(self, mission_id: int, timeout_s: float | None = None) -> MissionInfo:
        """Block until mission `mission_id` has ended (or wall-clock `timeout_s`)."""
        with self._lock:
            active = self._active
        if active is not None and active[0] == mission_id:
            active[1].join(timeout_s)
        return self.get(mission_id)

    def close(self) -> None:
        """Stop the active mission (shutdown)."""
        with self._lock:
            active = self._active
        if active is not None:
            active[1].stop("shutdown")

    # ------------------------------------------------------------------ reading
    def get(self, mission_id: int) -> MissionInfo:
        try:
            return MissionInfo.from_record(self.tables.mission(mission_id))
        except RecordNotFound as error:
            raise NotFound(str(error)) from error

    def current(self) -> MissionInfo | None:
        """The active mission, or the last one started here (None before any, or once
        its route was deleted, which takes its missions with it)."""
        with self._lock:
            active = self._active
        try:
            return None if active is None else self.get(active[0])
        except NotFound:
            return None

    def list(self) -> list[MissionInfo]:
        return [MissionInfo.from_record(r) for r in self.tables.missions()]

    # ------------------------------------------------------------------ internals
    def _record(self, mission_id: int, p: MissionProgress) -> None:
        ended = p.state in ("completed", "stopped")
        metrics: dict[str, Any] = {"legs": list(p.leg_metrics)}
        if ended:
            metrics |= self._goal_metrics(self.tables.mission(mission_id))
        leg_states = [_leg_state(p, i) for i in range(len(p.run_ids))]
        self.tables.update_mission(
            mission_id,
            state=p.state,
            leg=p.leg,
            progress=p.progress,
            stop_reason=p.stop_reason,
            metrics=metrics,
            legs=list(zip(p.run_ids, leg_states, strict=True)),
            ended=ended,
        )

    def _goal_metrics(self, record: MissionRecord) -> dict[str, Any]:
        """`goal_error_m` on the simulator (m): the robot's true position to the taught
        path's true pose at the goal."""
        truth = self._truth()
        if truth is None:
            return {}
        frames = self.store.teach_frames(record.goal_route_id, images=False)
        ok = np.all(np.isfinite(frames.truth[:, :2]), axis=1)
        if ok.sum() < 2:
            return {}
        d = route_distances_m(frames.wheels)[ok]
        x = float(np.interp(record.goal_distance_m, d, frames.truth[ok, 0]))
        y = float(np.interp(record.goal_distance_m, d, frames.truth[ok, 1]))
        return {"goal_error_m": round(math.hypot(truth.x_m - x, truth.y_m - y), 3)}


def _leg_state(p: MissionProgress, i: int) -> str:
    """Leg `i`'s state in mission progress `p`: the legs before the current one completed,
    the current one the mission's own state, the rest pending."""
    if p.state == "completed" or i < p.leg:
        return "completed"
    return p.state if i == p.leg else "pending"


def _plan_info(planned: PlannedMission) -> dict[str, Any]:
    plan = planned.plan
    info: dict[str, Any] = {
        "length_m": plan.length_m,
        "cost_m": plan.cost_m,
        "turnarounds": plan.turnarounds,
        "via": list(plan.via),
        "start": list(planned.start),
    }
    if planned.located is not None:
        info["start_confidence"] = planned.located.found.peak
    return info
