"""`SimRobotModel`: P3-AT skid-steer kinematics with limits, encoder noise and repeatable slip.

The model keeps three views of the robot:

* the *encoders*: the wheel servo makes the encoder-measured wheel speeds follow the
  setpoints, ramped by the acceleration limits; reported wheel distances add a small random
  error whose variance grows with distance (`encoder_noise_m` * |d|);
* the *ground truth*: each wheel's true rim travel is the encoder travel divided by
  ``1 + wheel_radius_error`` (the robot believes a wrong radius), and the ground travel loses
  the surface's slip fraction at the current position, so the same place slips the same way
  on every visit; on *rough ground* (`rough_slip`) each wheel also loses a random fraction of
  its travel, half-normal with scale `rough_slip` and drawn anew per `ROUGH_CELL_M` cell
  (again the same on every visit): a random turn disturbance of a skid-steer base on uneven
  grass;
* the *onboard odometry*: what the robot integrates from its reported wheel distances (what
  the ARCOS server reports in XPOS/YPOS/THPOS).

On a `terrain` (`server.sim.terrain`) the robot's four wheels rest on the height field, so
each snapshot carries its pitch and roll (`ModelState.attitude`), and rough patches add
their slip scale to `rough_slip`. The kinematics stay planar (a slope does not slow it).

With `obstacles` (`server.sim.collision`), solid things stop the robot: a step that would
take the footprint into a wall, trunk or post is not made; the wheels stall (the encoders
stand still, the servo reports zero speed) and the contact presses a bumper segment, both
reported in the SIP as on a real P3-AT, until a command drives the robot away from it. A
robot placed inside something (a teleport) may drive out of it.

Both truth and odometry use the skid-steer effective track of ARIA's DiffConvFactor
(2 / 0.0034 mm = 0.588 m), so with no noise, slip or radius error they agree exactly.
Deterministic given the seed, the command sequence and the step sizes. Pure (no clock, no
threads); the ARCOS server steps it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from core.types import Pose2D
from server.sim.collision import Contact, ContactChecker, Obstacles
from server.sim.terrain import FLAT, Attitude, Terrain

EFFECTIVE_TRACK_M = 2.0 / 0.0034 / 1000.0
SLIP_CELL_M = 0.02
ROUGH_CELL_M = 1.0
NOISE_BLOCK = 4096


class _Surface(Protocol):
    slip: float


class SurfaceWorld(Protocol):
    def surface_at(self, x_m: float, y_m: float) -> Any: ...


@dataclass(frozen=True, slots=True)
class ModelLimits:
    """Velocity and acceleration limits (SI).

    `max_speed_mps` / `max_turn_rate_radps` are the settable maxima (SETV / SETRV), capped
    by `top_speed_mps` / `top_turn_rate_radps`.
    """

    max_speed_mps: float = 0.75
    max_turn_rate_radps: float = math.radians(100.0)
    accel_mps2: float = 0.3
    decel_mps2: float = 0.6
    rot_accel_radps2: float = math.radians(100.0)
    rot_decel_radps2: float = math.radians(100.0)
    estop_decel_mps2: float = 3.0
    estop_rot_decel_radps2: float = math.radians(400.0)
    top_speed_mps: float = 1.2
    top_turn_rate_radps: float = math.radians(300.0)

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"ModelLimits.{name} must be positive and finite, got {value}")


@dataclass(frozen=True, slots=True)
class ModelState:
    """An atomic snapshot of the model (replaced, never mutated, at every step).

    Attributes
    ----------
    t_s:
        Simulated time integrated so far (s).
    truth, odometry:
        Ground-truth pose and the robot's onboard odometry pose (m, rad; odometry theta is
        unwrapped).
    v_mps, omega_radps:
        Body velocity as the encoders see it (m/s, rad/s).
    left_mps, right_mps:
        Encoder wheel speeds (m/s).
    left_m, right_m:
        Cumulative reported (encoder) wheel distances (m).
    truth_left_m, truth_right_m:
        Cumulative true ground travel of each wheel (m).
    slip:
        Slip fraction at the truth position during the last step.
    contact, stalled:
        The bumper contact that blocked the last step (None: it moved freely), and whether
        the wheels stalled against it (commanded but blocked).
    attitude:
        Pitch and roll on the terrain at the truth pose (`server.sim.terrain.Attitude`;
        flat without a terrain).
    """

    t_s: float
    truth: Pose2D
    odometry: Pose2D
    v_mps: float = 0.0
    omega_radps: float = 0.0
    left_mps: float = 0.0
    right_mps: float = 0.0
    left_m: float = 0.0
    right_m: float = 0.0
    truth_left_m: float = 0.0
    truth_right_m: float = 0.0
    slip: float = 0.0
    v_cmd_mps: float = 0.0
    omega_cmd_radps: float = 0.0
    estopped: bool = False
    contact: Contact | None = None
    stalled: bool = False
    attitude: Attitude = FLAT


def _ramp(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """Move `current` toward `target`: `accel` when speeding up, `decel` when slowing down."""
    if current == target:
        return current
    speeding_up = abs(target) > abs(current) and (current * target >= 0)
    rate = accel if speeding_up else decel
    step = rate * dt
    if abs(target - current) <= step:
        return target
    return current + math.copysign(step, target - current)


class SimRobotModel:
    """A simulated Pioneer P3-AT base.

    Parameters
    ----------
    world:
        Optional world with ``surface_at(x_m, y_m).slip`` (and ``range_at`` for sonar, used
        by the ARCOS server). Ignored for slip if `surface_fn` is given.
    seed:
        Seed of the encoder-noise generator.
    surface_fn:
        ``(x_m, y_m) -> slip`` fraction of wheel travel lost at that place (default: none,
        or the world's surfaces).
    pose:
        Initial ground-truth pose (default origin).
    limits:
        Velocity/acceleration limits.
    encoder_noise_m:
        Variance growth of each wheel's reported distance, m^2 per m travelled (0 = exact).
    wheel_radius_error:
        (left, right) fractional error of the wheel radius the robot assumes: reported
        distance = true rim travel * (1 + error).
    track_m:
        Effective skid-steer track (m).
    rough_slip:
        Scale of the rough-ground slip (fraction, 0 = flat ground; see the module docstring).
        Its cells are drawn from `seed` and the cell's position only.
    terrain:
        Height field (`server.sim.terrain`): the robot pitches and rolls on it
        (`ModelState.attitude`) and its rough patches add `Terrain.slip_scale_at` to
        `rough_slip` (None: flat ground).
    """

    def __init__(
        self,
        world: SurfaceWorld | None = None,
        *,
        seed: int = 0,
        surface_fn: Callable[[float, float], float] | None = None,
        pose: Pose2D | None = None,
        limits: ModelLimits | None = None,
        encoder_noise_m: float = 2e-6,
        wheel_radius_error: tuple[float, float] = (0.0, 0.0),
        track_m: float = EFFECTIVE_TRACK_M,
        rough_slip: float = 0.0,
        obstacles: Obstacles | None = None,
        terrain: Terrain | None = None,
    ) -> None:
        if encoder_noise_m < 0 or not math.isfinite(encoder_noise_m):
            raise ValueError(f"encoder_noise_m must be >= 0, got {encoder_noise_m}")
        if not track_m > 0:
            raise ValueError(f"track_m must be positive, got {track_m}")
        if any(not (e > -1.0 and math.isfinite(e)) for e in wheel_radius_error):
            raise ValueError(f"wheel_radius_error must be > -1, got {wheel_radius_error}")
        if not 0.0 <= rough_slip < 0.2:
            raise ValueError(f"rough_slip must be in [0, 0.2), got {rough_slip}")
        self.world = world
        if surface_fn is None and world is not None:
            surface_fn = lambda x, y: float(world.surface_at(x, y).slip)  # noqa: E731
        self._surface_fn = surface_fn
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._base_limits = limits or ModelLimits()
        self.limits = self._base_limits
        self.encoder_noise_m = encoder_noise_m
        self.wheel_radius_error = (float(wheel_radius_error[0]), float(wheel_radius_error[1]))
        self.track_m = track_m
        self._noise_buf = self._rng.standard_normal(NOISE_BLOCK)
        self._noise_i = 0
        self._slip = 0.0
        self._slip_cell: tuple[int, int] | None = None
        self.rough_slip = float(rough_slip)
        self._rough = (0.0, 0.0)
        self._rough_cell: tuple[int, int] | None = None
        self.terrain = terrain
        start = pose or Pose2D(0.0, 0.0, 0.0)
        self._state = ModelState(
            t_s=0.0, truth=start, odometry=Pose2D(0.0, 0.0, 0.0), attitude=self._attitude(start)
        )
        self._checker = ContactChecker(obstacles or Obstacles.none())
        self._inside = self._checker.contact(start) is not None

    # ------------------------------------------------------------------------ read-outs

    @property
    def obstacles(self) -> Obstacles:
        """The solid things the robot cannot drive into."""
        return self._checker.obstacles

    @obstacles.setter
    def obstacles(self, obstacles: Obstacles) -> None:
        self._checker = ContactChecker(obstacles)

    @property
    def state(self) -> ModelState:
        return self._state

    @property
    def truth(self) -> Pose2D:
        """Ground-truth pose (for evaluators, never for the navigator)."""
        return self._state.truth

    @property
    def odometry(self) -> Pose2D:
        """The robot's onboard odometry pose."""
        return self._state.odometry

    @property
    def wheel_distances(self) -> tuple[float, float]:
        """Cumulative reported (encoder) left/right wheel distances (m)."""
        return (self._state.left_m, self._state.right_m)

    @property
    def truth_wheel_distances(self) -> tuple[float, float]:
        """Cumulative true left/right ground travel (m)."""
        return (self._state.truth_left_m, self._state.truth_right_m)

    @property
    def velocity(self) -> tuple[float, float]:
        """(v m/s, omega rad/s) as the encoders see it."""
        return (self._state.v_mps, self._state.omega_radps)

    @property
    def moving(self) -> bool:
        s = self._state
        return abs(s.v_mps) > 1e-6 or abs(s.omega_radps) > 1e-6

    def slip_at(self, x_m: float, y_m: float) -> float:
        if self._surface_fn is None:
            return 0.0
        slip = float(self._surface_fn(x_m, y_m))
        return min(max(slip, 0.0), 0.95)

    def rough_slip_at(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(left, right) rough-ground slip fractions of the cell holding (x_m, y_m)."""
        return self._rough_slip_of(_cell(x_m, y_m, ROUGH_CELL_M))

    def _attitude(self, pose: Pose2D) -> Attitude:
        return FLAT if self.terrain is None else self.terrain.attitude(pose)

    def _rough_slip_of(self, cell: tuple[int, int]) -> tuple[float, float]:
        scale = self.rough_slip
        if self.terrain is not None:
            centre = ((cell[0] + 0.5) * ROUGH_CELL_M, (cell[1] + 0.5) * ROUGH_CELL_M)
            scale += self.terrain.slip_scale_at(*centre)
        if scale == 0.0:
            return (0.0, 0.0)
        cx, cy = cell
        draw = np.random.default_rng([self.seed, cx & 0xFFFFFFFF, cy & 0xFFFFFFFF, 0x7206])
        left, right = np.abs(draw.standard_normal(2)) * scale
        return (min(float(left), 0.5), min(float(right), 0.5))

    # ------------------------------------------------------------------------- commands

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Set the body velocity setpoint, clamped to the current maxima."""
        if not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
            raise ValueError(f"command must be finite, got ({v_mps}, {omega_radps})")
        lim = self.limits
        v = max(-lim.max_speed_mps, min(lim.max_speed_mps, v_mps))
        w = max(-lim.max_turn_rate_radps, min(lim.max_turn_rate_radps, omega_radps))
        # A zero command does not cancel an emergency stop's hard deceleration.
        estopped = self._state.estopped and v == 0.0 and w == 0.0
        self._state = replace(self._state, v_cmd_mps=v, omega_cmd_radps=w, estopped=estopped)

    def command_wheels(self, left_mps: float, right_mps: float) -> None:
        """Set wheel speed setpoints (VEL2), recomposed into translation and rotation."""
        v = 0.5 * (left_mps + right_mps)
        w = (right_mps - left_mps) / self.track_m
        self.command(v, w)

    def stop(self) -> None:
        """Zero setpoints; decelerate at the normal limits."""
        self._state = replace(self._state, v_cmd_mps=0.0, omega_cmd_radps=0.0)

    def estop(self) -> None:
        """Zero setpoints; decelerate at the emergency limits."""
        self._state = replace(self._state, v_cmd_mps=0.0, omega_cmd_radps=0.0, estopped=True)

    def set_max_speed(self, mps: float) -> None:
        top = self._base_limits.top_speed_mps
        value = self._base_limits.max_speed_mps if mps <= 0 else min(mps, top)
        self.limits = replace(self.limits, max_speed_mps=value)

    def set_max_turn_rate(self, radps: float) -> None:
        top = self._base_limits.top_turn_rate_radps
        value = self._base_limits.max_turn_rate_radps if radps <= 0 else min(radps, top)
        self.limits = replace(self.limits, max_turn_rate_radps=value)

    def set_accel(self, mps2: float) -> None:
        """SETA semantics: positive sets acceleration, negative sets deceleration."""
        if mps2 > 0:
            self.limits = replace(self.limits, accel_mps2=mps2)
        elif mps2 < 0:
            self.limits = replace(self.limits, decel_mps2=-mps2)

    def set_rot_accel(self, radps2: float) -> None:
        """SETRA semantics: positive sets acceleration, negative sets deceleration."""
        if radps2 > 0:
            self.limits = replace(self.limits, rot_accel_radps2=radps2)
        elif radps2 < 0:
            self.limits = replace(self.limits, rot_decel_radps2=-radps2)

    def reset_limits(self) -> None:
        self.limits = self._base_limits

    def reset(
        self, pose: Pose2D, *, reset_odometry: bool = False, odometry: Pose2D | None = None
    ) -> None:
        """Place the robot at a ground-truth pose, at rest.

        The onboard odometry continues unless `reset_odometry` (back to zero) or `odometry`
        (set to that pose, e.g. a robot that drove before the host connected) is given.
        """
        s = self._state
        if odometry is None:
            odometry = Pose2D(0.0, 0.0, 0.0) if reset_odometry else s.odometry
        self._state = replace(
            s,
            truth=pose,
            odometry=odometry,
            v_mps=0.0,
            omega_radps=0.0,
            left_mps=0.0,
            right_mps=0.0,
            v_cmd_mps=0.0,
            omega_cmd_radps=0.0,
            estopped=False,
            contact=None,
            stalled=False,
            attitude=self._attitude(pose),
        )
        self._inside = self._checker.contact(pose) is not None

    def reseed(self) -> None:
        """Restart the encoder-noise stream from `seed` (what came before no longer
        matters: a script's run is the same whatever the robot did before it)."""
        self._rng = np.random.default_rng(self.seed)
        self._noise_buf = self._rng.standard_normal(NOISE_BLOCK)
        self._noise_i = 0

    def reset_odometry(self) -> None:
        """SETO: onboard odometry back to (0, 0, 0)."""
        self._state = replace(self._state, odometry=Pose2D(0.0, 0.0, 0.0))

    # ----------------------------------------------------------------------------- step

    def _normal(self) -> float:
        if self._noise_i >= NOISE_BLOCK:
            self._noise_buf = self._rng.standard_normal(NOISE_BLOCK)
            self._noise_i = 0
        value = float(self._noise_buf[self._noise_i])
        self._noise_i += 1
        return value

    def step(self, dt_s: float) -> ModelState:
        """Advance `dt_s` seconds; returns the new snapshot."""
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        s = self._state
        lim = self.limits
        if s.estopped:
            accel, decel = lim.accel_mps2, lim.estop_decel_mps2
            raccel, rdecel = lim.rot_accel_radps2, lim.estop_rot_decel_radps2
        else:
            accel, decel = lim.accel_mps2, lim.decel_mps2
            raccel, rdecel = lim.rot_accel_radps2, lim.rot_decel_radps2
        v0, w0 = s.v_mps, s.omega_radps
        v1 = _ramp(v0, s.v_cmd_mps, accel, decel, dt_s)
        w1 = _ramp(w0, s.omega_cmd_radps, raccel, rdecel, dt_s)
        half = 0.5 * self.track_m
        # Encoder travel this step (trapezoid over the ramp).
        v_mid, w_mid = 0.5 * (v0 + v1), 0.5 * (w0 + w1)
        dl_enc = (v_mid - w_mid * half) * dt_s
        dr_enc = (v_mid + w_mid * half) * dt_s
        n_left, n_right = self._normal(), self._normal()
        k = self.encoder_noise_m
        dl_rep = dl_enc + n_left * math.sqrt(k * abs(dl_enc))
        dr_rep = dr_enc + n_right * math.sqrt(k * abs(dr_enc))
        # Ground truth: wrong assumed radius, then surface slip at the current place,
        # sampled at the centre of a SLIP_CELL_M grid cell (the same on every visit).
        cell = _cell(s.truth.x_m, s.truth.y_m, SLIP_CELL_M)
        if cell != self._slip_cell:
            self._slip = self.slip_at((cell[0] + 0.5) * SLIP_CELL_M, (cell[1] + 0.5) * SLIP_CELL_M)
            self._slip_cell = cell
        slip = self._slip
        rough_left, rough_right = 0.0, 0.0
        if self.rough_slip or self.terrain is not None:
            rough_cell = _cell(s.truth.x_m, s.truth.y_m, ROUGH_CELL_M)
            if rough_cell != self._rough_cell:
                self._rough = self._rough_slip_of(rough_cell)
                self._rough_cell = rough_cell
            rough_left, rough_right = self._rough
        el, er = self.wheel_radius_error
        dl_true = dl_enc / (1.0 + el) * (1.0 - slip) * (1.0 - rough_left)
        dr_true = dr_enc / (1.0 + er) * (1.0 - slip) * (1.0 - rough_right)
        truth = _integrate(s.truth, dl_true, dr_true, self.track_m)
        contact = None
        if dl_true or dr_true:
            contact = self._checker.contact(truth)
            if self._inside:  # placed inside something: free to drive out
                self._inside, contact = contact is not None, None
        if contact is not None:  # blocked: no travel, the wheels stall against it
            truth, v1, w1 = s.truth, 0.0, 0.0
            dl_rep = dr_rep = dl_true = dr_true = 0.0
        odometry = _integrate(s.odometry, dl_rep, dr_rep, self.track_m)
        truth = Pose2D(truth.x_m, truth.y_m, _wrap(truth.theta_rad))
        self._state = replace(
            s,
            t_s=s.t_s + dt_s,
            truth=truth,
            odometry=odometry,
            v_mps=v1,
            omega_radps=w1,
            left_mps=v1 - w1 * half,
            right_mps=v1 + w1 * half,
            left_m=s.left_m + dl_rep,
            right_m=s.right_m + dr_rep,
            truth_left_m=s.truth_left_m + dl_true,
            truth_right_m=s.truth_right_m + dr_true,
            slip=slip,
            contact=contact,
            stalled=contact is not None,
            attitude=s.attitude if truth == s.truth else self._attitude(truth),
        )
        return self._state


def _cell(x_m: float, y_m: float, size_m: float) -> tuple[int, int]:
    """Index of the `size_m` grid cell holding (x_m, y_m)."""
    return (math.floor(x_m / size_m), math.floor(y_m / size_m))


def _integrate(pose: Pose2D, dl: float, dr: float, track: float) -> Pose2D:
    d = 0.5 * (dl + dr)
    dth = (dr - dl) / track
    mid = pose.theta_rad + 0.5 * dth
    return Pose2D(pose.x_m + d * math.cos(mid), pose.y_m + d * math.sin(mid), pose.theta_rad + dth)


def _wrap(theta: float) -> float:
    return (theta + math.pi) % (2.0 * math.pi) - math.pi
