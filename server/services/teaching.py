"""`TeachController`: start and stop teaching a route, and remember where teaching ended.

Teaching records through a `TeachSession` (frames go to the store by the background
writer). Stopping marks the route complete, unless it is shorter than
`ServiceParams.min_route_m`: then it stays an incomplete route and `InvalidRequest` says so.
Where teaching ended (`teach_end`) lets a run refuse to start there
(`server.services.run_start.require_not_at_teach_end`); a teleport forgets it.
"""

from __future__ import annotations

from collections.abc import Callable

from server.drivers.base import RobotState
from server.services.activity import Activity
from server.services.errors import Conflict, InvalidRequest
from server.services.models import TeachProgress, TeachSummary
from server.services.params import ServiceParams
from server.services.ports import Hardware
from server.services.recorder import BackgroundWriter
from server.services.run_start import TeachEnd
from server.services.sim_preset import taught_info
from server.services.teach import TeachSession
from server.store import RouteStore


class TeachController:
    """Teaching sessions (see the module docstring).

    `robot_state` returns the newest robot state (the control loop's); `on_change` is
    called after teaching started or stopped (the runtime publishes its status).
    """

    def __init__(
        self,
        store: RouteStore,
        activity: Activity,
        hardware: Hardware,
        params: ServiceParams,
        writer: BackgroundWriter,
        *,
        robot_state: Callable[[], RobotState | None],
        on_change: Callable[[], None],
    ) -> None:
        self.store = store
        self._activity = activity
        self.hardware = hardware
        self.params = params
        self._writer = writer
        self._robot_state = robot_state
        self._on_change = on_change
        self.teach_end: TeachEnd | None = None

    def start(self, name: str) -> int:
        """Start recording a new route; returns its id. `Conflict` if busy."""
        hw = self.hardware
        with self._activity.lock:
            self._activity.require_idle("start teaching")
            world = hw.sim.world_name if hw.sim is not None else None
            condition = hw.sim.condition if hw.sim is not None else None
            info = taught_info(hw.sim.realism_name if hw.sim is not None else None)
            try:
                route_id = self.store.create_route(
                    name, world=world, condition=condition, info=info
                )
            except ValueError as error:
                raise InvalidRequest(str(error)) from error
            self._activity.teach = TeachSession(
                self.store,
                route_id,
                name.strip(),
                hw.clock.now(),
                self.params,
                submit=self._writer.submit,
            )
        self._on_change()
        return route_id

    def stop(self) -> TeachSummary:
        """Finish teaching: the route is marked complete. `Conflict` if not teaching."""
        with self._activity.lock:
            teach = self._activity.teach
            if teach is None:
                raise Conflict("not teaching")
            self._activity.teach = None
        teach.close()  # a frame the control loop offers right now is dropped, not written late
        self._writer.flush()
        state = self._robot_state()
        short = self.store.route(teach.route_id)
        if short.length_m < self.params.min_route_m:
            self._on_change()
            raise InvalidRequest(
                f"not saved as a route: only {short.length_m:.2f} m were taught (at least "
                f"{self.params.min_route_m:g} m are needed); its {short.frames} frames are "
                f"kept as incomplete route {short.id}, which you may delete"
            )
        if state is not None:  # known before the route is complete, so before any run of it
            x0, y0 = (
                float(v) for v in self.store.teach_frames(short.id, images=False).poses[0, :2]
            )
            with self._activity.lock:
                self.teach_end = TeachEnd(short.id, state.x_m, state.y_m, short.length_m, x0, y0)
        record = self.store.finish_route(teach.route_id)
        self._on_change()
        return TeachSummary(route_id=record.id, length_m=record.length_m, frames=record.frames)

    def progress(self) -> TeachProgress | None:
        """Live counters, or None when not teaching."""
        with self._activity.lock:
            teach = self._activity.teach
            return None if teach is None else teach.progress()
