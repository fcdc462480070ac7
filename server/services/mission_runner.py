"""`MissionRunner`: a mission's legs driven one after the other as runs (issue 16).

A mission's plan (`core.network.plan_path`) is a list of legs, each one route followed
forward or in reverse from one distance to another. The runner starts each leg as an
ordinary run (`RunController.start` with `direction` and `to_m`, so every safety stop of a
run applies), waits for it to end and goes on with the next; a leg's run that does not
complete (a safety stop, the operator, the E-STOP) ends the mission with its reason.

Hand-over: before each leg the robot is localised along the leg's route (the route's own
references, `core.global_localisation`); it must be found within `HANDOVER_M` of where
the leg starts (the junction), else the mission stops and says where it was found. The run
then starts from where the robot was found, turning on the spot first when the leg goes
the other way. Legs shorter than `run_start.MIN_RUN_M` (a junction met twice) are passed
over.

The runner owns one thread per mission; `stop` asks the active run to stop and waits for
the thread. State changes go to `on_change` (the mission service stores and publishes
them). Pure of HTTP and of the store.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

from server.services.errors import ServiceError
from server.services.models import Localised, RunInfo, RunStart
from server.services.run_start import MIN_RUN_M

log = logging.getLogger(__name__)

MissionState = Literal["planned", "running", "completed", "stopped"]
#: The robot must be found this close (m, along the route) to where a leg starts.
HANDOVER_M = 2.0
#: How long (s, wall) one leg's run may take before the mission gives up waiting.
LEG_TIMEOUT_S = 3600.0


class LegLike(Protocol):
    """One leg of a plan: route `route_id` from `from_m` to `to_m` (m, the route's axis as
    taught), followed "forward" or "reverse"."""

    @property
    def route_id(self) -> int: ...
    @property
    def from_m(self) -> float: ...
    @property
    def to_m(self) -> float: ...
    @property
    def direction(self) -> Literal["forward", "reverse"]: ...


class RunPort(Protocol):
    """What the runner needs of the runtime (`server.services.runtime.Runtime`)."""

    def localise(self, route_id: int) -> Localised: ...

    def start_run(
        self,
        route_id: int,
        method: Literal["zk", "matsumoto"] = "zk",
        direction: Literal["forward", "reverse"] = "forward",
        to_m: float | None = None,
    ) -> RunStart: ...

    def wait_run(self, run_id: int, timeout_s: float | None = None) -> RunInfo: ...

    def stop_run(self, run_id: int) -> RunInfo: ...


@dataclass(frozen=True, slots=True)
class MissionProgress:
    """Where a mission is: `state`, the leg being driven (`leg`, 0-based; the number of
    legs once completed), each leg's run (`run_ids`, None until started or when passed
    over), `progress` (0..1 of the plan's length driven), and `stop_reason`."""

    state: MissionState
    leg: int
    run_ids: tuple[int | None, ...]
    progress: float
    stop_reason: str | None = None
    leg_metrics: tuple[dict[str, object], ...] = field(default=())


class MissionRunner:
    """Drives the legs of one mission (see the module docstring)."""

    def __init__(
        self,
        port: RunPort,
        legs: Sequence[LegLike],
        *,
        method: Literal["zk", "matsumoto"] = "zk",
        on_change: Callable[[MissionProgress], None] = lambda _: None,
        handover_m: float = HANDOVER_M,
    ) -> None:
        if not legs:
            raise ValueError("a mission needs at least one leg")
        self.port = port
        self.legs = tuple(legs)
        self.method = method
        self.handover_m = handover_m
        self._on_change = on_change
        self._lock = threading.Lock()
        self._stop_asked: str | None = None
        self._active_run: int | None = None
        self._thread: threading.Thread | None = None
        total = sum(abs(g.to_m - g.from_m) for g in self.legs)
        self._total_m = total if total > 0 else 1.0
        self._progress = MissionProgress("planned", 0, (None,) * len(self.legs), 0.0)

    @property
    def progress(self) -> MissionProgress:
        with self._lock:
            return self._progress

    def start(self) -> None:
        """Drive the legs on a thread of the runner's own."""
        with self._lock:
            if self._thread is not None:
                raise RuntimeError("the mission has started already")
            self._thread = threading.Thread(target=self._drive, name="mission", daemon=True)
            self._progress = replace(self._progress, state="running")
        self._publish()
        self._thread.start()

    def request_stop(self, reason: str) -> None:
        """No further leg starts (never blocks: the caller stops the active run itself)."""
        with self._lock:
            if self._stop_asked is None:
                self._stop_asked = reason

    def stop(self, reason: str = "stopped by operator", timeout_s: float = 10.0) -> None:
        """End the mission: the active run stops, no further leg starts."""
        self.request_stop(reason)
        with self._lock:
            run_id, thread = self._active_run, self._thread
        if run_id is not None:
            try:
                self.port.stop_run(run_id)
            except ServiceError:
                log.exception("stopping the mission's run %s", run_id)
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    def join(self, timeout_s: float | None = None) -> MissionProgress:
        """Wait until the mission has ended (or `timeout_s`, wall); its progress."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
        return self.progress

    # ------------------------------------------------------------------ the thread
    def _drive(self) -> None:
        try:
            for k, leg in enumerate(self.legs):
                reason = self._drive_leg(k, leg)
                if reason is not None:
                    self._end("stopped", k, reason)
                    return
            self._end("completed", len(self.legs), None)
        except Exception as error:  # the mission ends; the robot is stopped by its run
            log.exception("mission failed")
            self._end("stopped", self.progress.leg, f"internal error: {error}")

    def _drive_leg(self, k: int, leg: LegLike) -> str | None:
        """Drive leg `k`; None when it completed (or was passed over), else why not."""
        with self._lock:
            asked = self._stop_asked
            self._progress = replace(self._progress, leg=k)
        if asked is not None:
            return asked
        self._publish()
        if abs(leg.to_m - leg.from_m) < MIN_RUN_M:
            return None  # a junction met twice: nothing to drive
        where = f"leg {k + 1} of {len(self.legs)} (route {leg.route_id})"
        try:
            found = self.port.localise(leg.route_id)
        except ServiceError as error:
            return f"{where}: cannot localise: {error}"
        f = found.found
        if not f.on_route or abs(f.distance_m - leg.from_m) > self.handover_m:
            seen = f"found at {f.distance_m:.1f} m" if f.on_route else "not found on it"
            return (
                f"{where}: hand-over failed: the robot is {seen}, the leg starts at "
                f"{leg.from_m:.1f} m (within {self.handover_m:g} m)"
            )
        try:
            started = self.port.start_run(
                leg.route_id, self.method, leg.direction, to_m=float(leg.to_m)
            )
        except ServiceError as error:
            return f"{where}: the run did not start: {error}"
        with self._lock:
            self._active_run = started.run_id
            ids = list(self._progress.run_ids)
            ids[k] = started.run_id
            self._progress = replace(self._progress, run_ids=tuple(ids))
            asked = self._stop_asked
        self._publish()
        if asked is not None:  # stop asked while the run was starting
            self.port.stop_run(started.run_id)
        info = self.port.wait_run(started.run_id, timeout_s=LEG_TIMEOUT_S)
        if info.state == "running":
            info = self.port.stop_run(started.run_id)
        with self._lock:
            self._active_run = None
            done = sum(abs(g.to_m - g.from_m) for g in self.legs[:k])
            share = 1.0 if info.state == "completed" else info.progress
            part = abs(leg.to_m - leg.from_m) * share
            self._progress = replace(
                self._progress,
                progress=min(1.0, (done + part) / self._total_m),
                leg_metrics=(*self._progress.leg_metrics, dict(info.metrics)),
            )
        if info.state != "completed":
            return f"{where}: {info.stop_reason or info.state}"
        return None

    def _end(self, state: MissionState, leg: int, reason: str | None) -> None:
        with self._lock:
            self._progress = replace(
                self._progress,
                state=state,
                leg=leg,
                stop_reason=reason,
                progress=1.0 if state == "completed" else self._progress.progress,
            )
        self._publish()

    def _publish(self) -> None:
        try:
            self._on_change(self.progress)
        except Exception:  # a failing observer never stops the robot's mission
            log.exception("mission observer failed")
