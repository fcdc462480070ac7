"""Small hardware interfaces: every robot and camera (real or simulated) implements these.

Implementations: `server.drivers.p3at.driver.P3atRobot` (the real robot over ARCOS, also used
against the simulated robot's ARCOS server), `server.drivers.camera.OpenCvCamera` /
`ReplayCamera`, and `server.sim.camera.SimCamera`. Hardware is chosen explicitly; nothing
falls back from the real robot to the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import NDArray


class OpenCloseContext:
    """`with device:` opens the device and always closes it, whatever happens inside."""

    def open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass(frozen=True, slots=True)
class RobotState:
    """The latest robot status, in SI units.

    `x_m, y_m, theta_rad` are the robot's odometry pose (unwrapped, not ground truth);
    `left_m, right_m` are cumulative per-wheel distances since connect; `stamp_s` is the
    `time.monotonic()` of the status packet that produced this state.
    """

    stamp_s: float
    x_m: float
    y_m: float
    theta_rad: float
    left_m: float
    right_m: float
    v_mps: float
    omega_radps: float
    battery_v: float
    motors_enabled: bool
    stalled: bool = False
    bumpers: int = 0
    sonar_m: tuple[float, ...] = field(default_factory=tuple)


@dataclass(frozen=True, slots=True)
class SonarPose:
    """One sonar transducer on the robot body: position (m, robot frame, x forward, y left)
    and pointing angle (rad, CCW)."""

    x_m: float
    y_m: float
    angle_rad: float


@dataclass(frozen=True, slots=True)
class RobotInfo:
    """Identity reported by the robot at connect (SYNC2)."""

    name: str
    robot_class: str
    subclass: str


@runtime_checkable
class Robot(Protocol):
    """A differential-drive robot base.

    `sonar_poses` is where the transducers of `RobotState.sonar_m` sit (same order), so the
    services place echoes without knowing the robot model. Optional capabilities are
    declared below (`Reconnectable`, `StatusWaiter`), not probed by name.
    """

    info: RobotInfo | None

    @property
    def sonar_poses(self) -> tuple[SonarPose, ...]:
        """The sonar ring's transducer poses, in `RobotState.sonar_m` order (may be empty)."""

    def open(self) -> None:
        """Connect, handshake and enable the motors. Raises `DriverInitError`."""

    def close(self) -> None:
        """Stop, disable motors and disconnect. Safe to call twice."""

    def set_velocity(self, v_mps: float, omega_radps: float) -> None:
        """Command forward speed (m/s) and turn rate (rad/s), clamped to the robot's limits."""

    def stop(self) -> None:
        """Command zero velocity."""

    def estop(self) -> None:
        """Emergency stop: halt at once, ignoring deceleration limits."""

    def state(self) -> RobotState:
        """The latest status. Raises `LinkLost` if the link has gone silent."""

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


@runtime_checkable
class Reconnectable(Protocol):
    """A robot whose lost link can be re-opened in place (the odometry frame restarts)."""

    def reconnect(self) -> None:
        """Close and re-open the link (full handshake). Raises `DriverInitError`."""


@runtime_checkable
class StatusWaiter(Protocol):
    """A robot that can wait for its next status packet (lockstep on the simulator)."""

    def wait_for_state(
        self, *, newer_than: float | None = None, timeout_s: float = 1.0
    ) -> RobotState:
        """The first state stamped after `newer_than` (s); `LinkLost` after `timeout_s`."""


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera image: BGR uint8 `(H, W, 3)` (or grey `(H, W)`), with its monotonic stamp."""

    image: NDArray[np.uint8]
    stamp_s: float
    sequence: int


@runtime_checkable
class Camera(Protocol):
    """A source of raw (donut) camera frames."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def read(self) -> CameraFrame:
        """The newest frame. Raises `CameraStale` if it is older than the allowed age."""

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
