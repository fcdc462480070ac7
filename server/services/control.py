"""`ControlLoop`: the thread that paces the runtime, senses, and hands each tick on.

Each tick (at `ServiceParams.loop_hz` of the hardware clock while teaching or repeating,
`idle_hz` otherwise) reads the camera and the robot, unwarps a new frame, and passes the
result as one `Tick` to the runtime's handler. On the simulator in lockstep
(`ServiceParams.sim_time == "lockstep"`) the loop owns simulated time: each tick first moves
the world on by one period, then pairs the frame with the status packet the robot sent for
that instant, and paces itself to at most `time_scale` x real time.

It also keeps what sensing knows between ticks — the newest robot state, link health, the
camera rate, the newest panorama — and, while idle, re-opens a lost robot link in its own
thread. The camera model is parsed once and the unwarp map rebuilt only when the model or
the frame size changes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel, UnwarpMap, build_unwarp_map
from core.image import unwarp
from core.types import Pose2D
from server.drivers.base import CameraFrame, Reconnectable, RobotState, StatusWaiter
from server.drivers.errors import CameraStale, DriverError, LinkLost
from server.services.activity import Activity
from server.services.errors import HardwareUnavailable
from server.services.params import ServiceParams
from server.services.ports import Hardware

log = logging.getLogger(__name__)

#: Lockstep: wall seconds a tick waits for the robot's status packet of its instant...
STATUS_WAIT_S = 0.5
#: ...and after a tick whose packet never came (a severed link: simulated time must move on
#: for the driver's link watchdog, which also counts simulated time, to see the silence).
STATUS_RETRY_S = 0.05


@dataclass(frozen=True, slots=True)
class Tick:
    """What one control tick sensed (runtime-clock seconds).

    `panorama` is the unwarped image of a *new* camera frame (None when the camera delivered
    nothing new); `since_new_frame_s` is the time since the newest new frame; the errors say
    why the camera or the robot link gave nothing. `scene_epoch` is the simulator's
    teleport count when sensing began (`ControlLoop.scene_epoch`): a tick of an older one
    shows a place the robot has left.
    """

    t_s: float
    frame: CameraFrame | None
    panorama: NDArray[np.uint8] | None
    state: RobotState | None
    truth: Pose2D | None
    camera_error: str | None
    link_error: str | None
    since_new_frame_s: float
    scene_epoch: int = 0


class ControlLoop:
    """The control thread and the sensing state (see the module docstring).

    Parameters
    ----------
    hardware, params:
        What to sense and how fast.
    activity:
        Busy (teaching or repeating) ticks run at `loop_hz`, idle ones at `idle_hz`; a lost
        link is re-opened only while idle.
    on_tick:
        The runtime's handler of each `Tick` (an exception there stops the robot through
        `on_error` and the loop carries on).
    on_tick_wall:
        Receives each tick's wall time (s), sensing and handling together.
    on_error:
        Called after a tick raised (the runtime stops the robot).
    camera_model:
        Loads the camera model for `hardware.camera_file` (parsed once).
    """

    def __init__(
        self,
        hardware: Hardware,
        params: ServiceParams,
        activity: Activity,
        *,
        on_tick: Callable[[Tick], None],
        on_tick_wall: Callable[[float], None],
        on_error: Callable[[], None],
        camera_model: Callable[[], CameraModel],
    ) -> None:
        self.hardware = hardware
        self.params = params
        self._activity = activity
        self._on_tick = on_tick
        self._on_tick_wall = on_tick_wall
        self._on_error = on_error
        self._load_camera_model = camera_model
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._camera_model: CameraModel | None = None  # guarded by _lock, with the map
        self._unwarp: UnwarpMap | None = None
        self._model_version = 0  # +1 at each set_camera_model
        self.robot_state: RobotState | None = None
        self.link_ok = False
        self.camera_fps = 0.0
        self._panorama: tuple[float, NDArray[np.uint8]] | None = None  # (clock s, newest)
        self._scene_epoch = 0  # +1 at each teleport: frames read before it show another place
        self._last_frame_seq: int | None = None
        self._last_new_frame_t: float | None = None
        self._last_reconnect = time.monotonic()
        self._reconnect_thread: threading.Thread | None = None
        self._status_came = True  # lockstep: the last tick's status packet arrived
        self.loop_errors = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        thread = threading.Thread(target=self._run, name="retrace-control", daemon=True)
        self._thread = thread
        thread.start()

    def stop(self) -> None:
        """Stop the loop and wait for it (and a reconnect attempt) to end."""
        self._stop_event.set()
        for thread in (self._thread, self._reconnect_thread):
            if thread is not None:
                thread.join(timeout=5.0)

    @property
    def stopping(self) -> bool:
        return self._stop_event.is_set()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ sensing state
    def scene_moved(self) -> None:
        """The simulator teleported the robot: forget the newest frame and panorama, and
        drop any frame a tick read before now."""
        with self._lock:
            self._last_frame_seq = None
            self._panorama = None
            self._scene_epoch += 1

    def recent_panorama(self, wait_s: float = 2.0) -> NDArray[np.uint8]:
        """The newest panorama, waiting up to `wait_s` (wall clock) for one no older than
        `camera_stale_s` (e.g. just after the simulator moved the robot)."""
        deadline = time.monotonic() + wait_s
        while True:
            with self._lock:
                latest = self._panorama
            if latest is not None and self.hardware.clock.now() - latest[0] <= (
                self.params.camera_stale_s
            ):
                return latest[1]
            if time.monotonic() >= deadline:
                raise HardwareUnavailable("no recent camera image to check the start against")
            time.sleep(0.02)

    def camera_model(self) -> CameraModel:
        """The camera model frames are unwarped with (the camera file's, read once, unless
        one was set)."""
        with self._lock:
            model, version = self._camera_model, self._model_version
        if model is not None:
            return model
        loaded = self._load_camera_model()
        with self._lock:
            if self._model_version == version:  # no model was set while the file was read
                self._camera_model = loaded
            return self._camera_model or loaded

    def set_camera_model(self, model: CameraModel | None) -> None:
        """Unwarp with `model` from the next frame on (None: read `hardware.camera_file`
        again)."""
        with self._lock:
            self._camera_model = model
            self._unwarp = None
            self._model_version += 1

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        hw = self.hardware
        clock = hw.clock
        sim = hw.sim if self.params.sim_time == "lockstep" else None
        waiter = hw.robot if isinstance(hw.robot, StatusWaiter) else None
        if sim is not None:
            sim.begin_lockstep()
        next_t = clock.now()
        try:
            while not self._stop_event.is_set():
                busy = self._activity.busy()
                period = 1.0 / (self.params.loop_hz if busy else self.params.idle_hz)
                wall0 = time.perf_counter()
                if sim is not None:
                    # Lockstep: move the world on by one camera period, then pair the frame
                    # with the status packet the robot sent for this instant.
                    prev = self.robot_state.stamp_s if self.robot_state is not None else None
                    sim.step_to(clock.now() + period)
                    if waiter is not None and prev is not None:
                        self._await_status(waiter, prev)
                tick0 = time.perf_counter()
                try:
                    self._on_tick(self._sense())
                except Exception:
                    self.loop_errors += 1
                    log.exception("control loop error")
                    self._on_error()
                self._on_tick_wall(time.perf_counter() - tick0)
                if sim is not None:
                    # pace to at most time_scale x real time
                    wait_wall = period / clock.time_scale - (time.perf_counter() - wall0)
                else:
                    next_t += period
                    now = clock.now()
                    if next_t < now:  # fell behind: do not try to catch up
                        next_t = now
                    wait_wall = (next_t - now) / clock.time_scale
                if wait_wall > 0:
                    self._stop_event.wait(wait_wall)
        finally:
            if sim is not None:
                sim.end_lockstep()

    def _await_status(self, waiter: StatusWaiter, newer_than: float) -> None:
        """Lockstep: wait for the status packet the robot sent for this instant, briefly
        when the last tick's never came."""
        timeout = STATUS_WAIT_S if self._status_came else STATUS_RETRY_S
        try:
            waiter.wait_for_state(newer_than=newer_than, timeout_s=timeout)
        except DriverError:
            self._status_came = False
        else:
            self._status_came = True

    @property
    def scene_epoch(self) -> int:
        """+1 at each teleport of the simulated robot (`scene_moved`)."""
        with self._lock:
            return self._scene_epoch

    def _sense(self) -> Tick:
        hw = self.hardware
        t = hw.clock.now()
        with self._lock:
            epoch = self._scene_epoch  # before the camera: a teleport after it voids the frame
        frame: CameraFrame | None = None
        camera_error: str | None = None
        try:
            frame = hw.camera.read()
        except CameraStale as error:
            camera_error = f"camera stale: {error}"
        except DriverError as error:
            camera_error = f"camera error: {error}"
        state: RobotState | None = None
        link_error: str | None = None
        try:
            state = hw.robot.state()
        except LinkLost as error:
            link_error = str(error) or "no status from the robot"
        except DriverError as error:
            link_error = f"{type(error).__name__}: {error}"
        if link_error is not None:
            self._maybe_reconnect()
        truth = hw.sim.truth() if hw.sim is not None else None
        new_frame = frame is not None and frame.sequence != self._last_frame_seq
        if frame is not None and new_frame:
            if self._last_new_frame_t is not None and t > self._last_new_frame_t:
                fps = 1.0 / (t - self._last_new_frame_t)
                self.camera_fps = fps if self.camera_fps == 0 else 0.8 * self.camera_fps + 0.2 * fps
            self._last_new_frame_t = t
            self._last_frame_seq = frame.sequence
        self.robot_state = state
        self.link_ok = link_error is None
        panorama = self._unwarp_frame(frame.image) if frame is not None and new_frame else None
        if panorama is not None:
            with self._lock:
                if self._scene_epoch == epoch:
                    self._panorama = (t, panorama)
        last_new = self._last_new_frame_t if self._last_new_frame_t is not None else t
        return Tick(
            t_s=t,
            frame=frame,
            panorama=panorama,
            state=state,
            truth=truth,
            camera_error=camera_error,
            link_error=link_error,
            since_new_frame_s=t - last_new,
            scene_epoch=epoch,
        )

    def _unwarp_frame(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        with self._lock:
            umap, version = self._unwarp, self._model_version
        if umap is None or umap.raw_shape != image.shape[:2]:
            umap = build_unwarp_map(self.camera_model(), image.shape)
            with self._lock:
                if self._model_version == version:  # a map of the model still in use
                    self._unwarp = umap
        return unwarp(image, umap)

    def _maybe_reconnect(self) -> None:
        """While idle, try to re-open a lost robot link every `reconnect_s` (wall clock).

        Runs in its own thread (the handshake needs the simulator's clock, which this loop
        drives, to move on). Never while teaching or repeating: a reconnect restarts the
        robot's odometry frame.
        """
        robot = self.hardware.robot
        if not isinstance(robot, Reconnectable):
            return
        now = time.monotonic()
        with self._activity.lock:
            if self._activity.busy():
                return
            if now - self._last_reconnect < self.params.reconnect_s:
                return
            if self._reconnect_thread is not None and self._reconnect_thread.is_alive():
                return
            self._last_reconnect = now

        def attempt() -> None:
            try:
                robot.reconnect()
                log.info("robot link re-established")
            except Exception as error:
                log.warning("robot reconnect failed: %s", error)

        thread = threading.Thread(target=attempt, name="retrace-reconnect", daemon=True)
        self._reconnect_thread = thread
        thread.start()
