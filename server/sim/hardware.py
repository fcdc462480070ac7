"""`SimHardware`: the whole simulated robot, wired exactly like the real one.

world + `SimRobotModel` + `ArcosServer` (serving ARCOS over TCP or a pty) + the real
`P3atRobot` driver connected to it + `SimCamera` rendering the world at the true pose, all
on one `SimClock`. The services drive it through the same `Robot`/`Camera` protocols as the
real P3-AT, so the serial protocol, the driver's keep-alive and link watchdog are exercised
in every simulated run.

Faults for safety tests and demos (all reversible): `sever_link()` (pull the serial cable),
`freeze_camera()` (the camera keeps returning its last frame), `cover_camera()` (black
frames), `set_stall()` / `press_bumpers()` (the robot's SIP reports a motor stall / bumper
contact), `add_obstacle()` (a round obstacle the sonar sees).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from core.types import Pose2D
from server.data import SIM_CAMERA_FILE
from server.drivers.base import CameraFrame, OpenCloseContext
from server.drivers.errors import CameraStale
from server.drivers.p3at import protocol as proto
from server.sim.arcos_server import ArcosServer
from server.sim.clock import SimClock
from server.sim.collision import Obstacles, world_obstacles
from server.sim.robot_model import SimRobotModel
from server.sim.stepping import StepGate, Stepper

#: `SimHardware.scripted` restarts simulated time on a multiple of this (s).
SCRIPT_EPOCH_S = 1000.0


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A solid vertical cylinder seen by the sonar (not by the camera): centre and radius (m)."""

    x_m: float
    y_m: float
    radius_m: float


def ray_circle_distance(
    x: float, y: float, bearing: float, obstacle: Obstacle, max_range_m: float
) -> float:
    """Distance along the ray from (x, y) at world `bearing` to the obstacle (or max)."""
    dx, dy = math.cos(bearing), math.sin(bearing)
    ox, oy = obstacle.x_m - x, obstacle.y_m - y
    along = ox * dx + oy * dy
    perp2 = ox * ox + oy * oy - along * along
    r2 = obstacle.radius_m**2
    if perp2 > r2:
        return max_range_m
    half = math.sqrt(r2 - perp2)
    near = along - half
    if near >= 0:
        return min(near, max_range_m)
    if along + half >= 0:
        return 0.0  # the sonar is inside the obstacle
    return max_range_m


class FaultyArcosServer(ArcosServer):
    """`ArcosServer` whose SIPs can report injected motor stalls and bumper contacts."""

    def __init__(self, model: SimRobotModel, **kwargs: Any) -> None:
        super().__init__(model, **kwargs)
        self.injected_stall_bumpers = 0
        self.unplugged = False

    def unplug(self) -> None:
        """Pull the cable: current links go silent and new connections hear nothing either
        (`ArcosServer.sever` alone lets a reconnecting driver in on a fresh link)."""
        self.unplugged = True
        self.sever()

    def plug_in(self) -> None:
        self.unplugged = False
        self.restore()

    def _on_bytes(self, link: Any, data: bytes) -> None:
        if self.unplugged:
            link.severed = True
            return
        super()._on_bytes(link, data)

    def build_sip(self) -> proto.StandardSip:
        sip = super().build_sip()
        if not self.injected_stall_bumpers:
            return sip
        return replace(sip, stall_bumpers=sip.stall_bumpers | self.injected_stall_bumpers)


class FaultyCamera(OpenCloseContext):
    """Wraps a `Camera`: passes frames through unless frozen (last frame again, stale
    stamp) or covered (black frames)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.frozen = False
        self.covered = False
        self._last: CameraFrame | None = None

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        self.inner.close()

    def read(self) -> CameraFrame:
        if self.frozen:
            if self._last is None:
                raise CameraStale("the camera produced no frame")
            return self._last
        frame: CameraFrame = self.inner.read()
        if self.covered:
            frame = CameraFrame(np.zeros_like(frame.image), frame.stamp_s, frame.sequence)
        self._last = frame
        return frame


class SimHardware(OpenCloseContext):
    """The simulated robot and camera (see the module docstring).

    Parameters
    ----------
    world_name, seed:
        `server.sim.world.build_world(world_name, seed)`; the seed also seeds the robot
        model and the renderer.
    condition:
        Lighting condition name (`server.sim.conditions.CONDITIONS`).
    time_scale:
        Simulated seconds per wall second (`SimClock`).
    start_pose:
        Initial true pose (default: the start of the world's "short" route).
    occluders:
        Dynamic occluders for the renderer ("none", "pedestrians", ...), see
        `server.sim.occluders`.
    transport:
        How the driver reaches the ARCOS server: "tcp" (``socket://127.0.0.1:PORT``) or
        "pty" (a pseudo-terminal).
    model_kwargs:
        Extra `SimRobotModel` arguments (e.g. ``wheel_radius_error``).
    world:
        A prebuilt `World` (building one takes seconds; tests share one).
    render_options:
        `server.sim.render.RenderOptions` for the renderer (default: its defaults).
    link_timeout_s:
        The driver's link timeout (s of silence on both the wall clock and the simulated
        one; real hardware uses 0.5 s of wall time).
    realism:
        `server.sim.realism` preset: ``"easy"`` (flat ground, still camera) or ``"campus"``
        (terrain under the robot and the camera, camera effects on top of
        `render_options`).
    world_change:
        `server.sim.world_change.WorldChange`: the world of a later visit than teaching
        (things moved, added, removed; season; wet ground). None: the world as built.
    scene_change, season:
        Shorthands for ``WorldChange(structure=scene_change)`` and for a later season,
        ``WorldChange(foliage=1 - 0.8 season, grass_dry=season)`` (0 = as taught, 1 = late
        autumn; the `structure` and `season` sweep axes); both may be given; ignored when
        `world_change` is.
    terrain_amplitude:
        The terrain's `TerrainParams.amplitude` instead of the preset's (1 = `campus`; the
        `terrain` sweep axis; under `easy` it scales the `campus` terrain's parts).
    """

    def __init__(
        self,
        *,
        world_name: str = "campus",
        seed: int = 0,
        condition: str | None = None,
        time_scale: float = 1.0,
        start_pose: Pose2D | None = None,
        occluders: str = "none",
        transport: Literal["tcp", "pty"] = "tcp",
        camera_file: Path = SIM_CAMERA_FILE,
        model_kwargs: dict[str, Any] | None = None,
        world: Any = None,
        render_options: Any = None,
        link_timeout_s: float = 2.0,
        realism: str = "easy",
        world_change: Any = None,
        scene_change: float = 0.0,
        season: float = 0.0,
        terrain_amplitude: float | None = None,
    ) -> None:
        from server.drivers.p3at.driver import P3atRobot
        from server.sim.conditions import TEACHING_CONDITION
        from server.sim.realism import realism as lookup_realism
        from server.sim.terrain import build_terrain
        from server.sim.world import build_world

        self.clock = SimClock(time_scale)
        self.world_name = world_name
        self.seed = seed
        self.realism = lookup_realism(realism)  # ValueError for an unknown name
        if world is None:
            world = build_world(world_name, seed=seed, indoor=self.realism.indoor)
        self.world = world
        if world_change is None and (scene_change or season):
            from server.sim.world_change import WorldChange

            world_change = WorldChange(
                structure=scene_change,
                foliage=round(1.0 - 0.8 * season, 9),
                grass_dry=season,
                seed=seed,
            )
        if world_change is not None:
            from server.sim.clouds import CloudShadows
            from server.sim.render import RenderOptions
            from server.sim.world_change import changed_world

            self.world = changed_world(self.world, world_change)
            if world_change.clouds > 0:
                clouds = CloudShadows(cover=world_change.clouds, seed=world_change.seed)
                render_options = replace(render_options or RenderOptions(), clouds=clouds)
        self.world_change = world_change
        terrain = self.realism.terrain
        if terrain_amplitude is not None:
            terrain = replace(terrain, amplitude=terrain_amplitude)
        self.terrain = build_terrain(self.world, terrain, seed=seed)
        if self.realism.name != "easy":
            render_options = self.realism.render_options(render_options)
        self.render_options = render_options
        self.camera_file = camera_file
        self.occluders = occluders
        self._condition = condition or TEACHING_CONDITION
        if start_pose is None:
            start_pose = self.world.routes["short"].start_pose
        self.obstacles: list[Obstacle] = []
        self._lock = threading.Lock()
        # a lockstep step moves the clock, then the physics: truth() waits for both
        self._step_lock = threading.Lock()
        self._gate = StepGate()
        solid = self.world.walls.solid  # not a lintel over a door
        self._solid = world_obstacles(
            self.world.walls.a[solid], self.world.walls.b[solid], self.world.billboards.pos,
            self.world.billboards.radius,
        )
        self.model = SimRobotModel(
            self.world,
            seed=seed,
            pose=start_pose,
            obstacles=self._solid,
            terrain=self.terrain,
            **(model_kwargs or {}),
        )
        if occluders == "market":
            self._update_solid()
        self.arcos = FaultyArcosServer(
            self.model,
            clock_fn=self.clock.now,
            time_scale=time_scale,
            range_fn=self._range,
        )
        if transport == "tcp":
            url = f"socket://127.0.0.1:{self.arcos.serve_tcp()}"
        elif transport == "pty":
            url = self.arcos.open_pty()
        else:
            raise ValueError(f"transport must be 'tcp' or 'pty', got {transport!r}")
        self.url = url
        # Lockstep (see `SimClock`) sends no status packet while the services loop computes
        # a frame: the driver judges the link's silence on the simulated clock as well as
        # the wall's (it must last on both), so a step that takes seconds of wall time does
        # not lose the link. Free running at `time_scale` > 1 the wall clock decides, hence
        # a timeout longer than real hardware's for a loaded machine.
        self.robot = P3atRobot(url, link_timeout_s=link_timeout_s, clock=self.clock)
        self._sim_camera = self._build_camera(self._condition)
        self.camera = FaultyCamera(self._sim_camera)
        self._opened = False

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Start the physics, connect the driver (full ARCOS handshake), open the camera."""
        self.arcos.start()
        self.robot.open()
        self.camera.open()
        self._opened = True

    def close(self) -> None:
        """Stop the robot and tear everything down (idempotent)."""
        for closer in (self.robot.close, self.camera.close, self.arcos.stop):
            with contextlib.suppress(Exception):  # teardown always runs to the end
                closer()
        self._opened = False

    # ------------------------------------------------------------------ simulator control
    @property
    def realism_name(self) -> str:
        """The realism preset's name (recorded with the routes taught on it)."""
        return self.realism.name

    @property
    def condition(self) -> str:
        return self._condition

    def truth(self) -> Pose2D:
        """The robot's true pose (world frame), at the clock's time also in lockstep: a
        reader woken by the clock waits for the physics half of the step."""
        with self._step_lock:
            pose = self.arcos.truth()
        assert isinstance(pose, Pose2D)
        return pose

    def reset(self, pose: Pose2D, condition: str | None = None) -> None:
        """Move the robot (stopped) to `pose`; odometry carries on (no jump in increments).

        `condition` (a `CONDITIONS` name) changes the lighting from now on. Raises
        `ValueError` for a pose outside the world's ground (or not finite).
        """
        x0, y0, x1, y1 = self.world.bounds
        if not (x0 <= pose.x_m <= x1 and y0 <= pose.y_m <= y1 and math.isfinite(pose.theta_rad)):
            raise ValueError(
                f"pose ({pose.x_m:.6g}, {pose.y_m:.6g}) m is outside the world "
                f"{self.world.name!r}: x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}] m"
            )
        if condition is not None and condition != self._condition:
            from server.sim.conditions import condition as lookup

            condition = lookup(condition).name  # ValueError for a malformed name
            camera = self._build_camera(condition)
            camera.open()
            old = self._sim_camera
            self._sim_camera = camera
            self.camera.inner = camera
            self._condition = condition
            with contextlib.suppress(Exception):
                old.close()
        self.arcos.reset_pose(pose)
        self._sim_camera.invalidate()  # this frame period's image shows the old pose

    def set_occluders(self, occluders: str) -> None:
        """Change the dynamic occluders: "none", "pedestrians" (a crowd walking the
        footpaths near the short route) or "market" (stalls + shoppers); rebuilds the
        renderer."""
        self.occluders = occluders
        with self._lock:
            self._update_solid()  # the market's stalls are solid too
        camera = self._build_camera(self._condition)
        camera.open()
        self._sim_camera = camera
        self.camera.inner = camera

    # ------------------------------------------------------------------ lockstep
    def begin_lockstep(self) -> None:
        """Hand simulated time to the caller of `step_to` (see `SimClock`)."""
        self.clock.begin_lockstep()

    def step_to(self, t_s: float) -> None:
        """Lockstep: advance simulated time and the robot physics to `t_s` now (the ARCOS
        server emits the status packets due on the way). Commands the driver has sent
        before the call act from now on (`ArcosServer.drain`). While a script holds the
        steps (`scripted`), waits here for its grant. The time is rounded to the
        microsecond, so the same steps from the same start give the same floats."""
        t_s = round(t_s + self._gate.pass_through(), 6)
        with self._step_lock:
            self.arcos.drain(sent_bytes=self.robot.stats().bytes_tx)
            self.clock.advance_to(t_s)
            self.arcos.advance_to(t_s)

    def end_lockstep(self) -> None:
        self.clock.end_lockstep()

    @contextlib.contextmanager
    def scripted(self, epoch_s: float = SCRIPT_EPOCH_S) -> Iterator[Stepper]:
        """Lockstep: hold the control loop's steps for a script (`server.sim.stepping`).

        On entry the loop waits at its next step with the robot at rest; the world then
        restarts on the next multiple of `epoch_s` of simulated time (the time, the status
        packet cycle, the encoder noise and the camera's exposure), so what the script does
        next gives the same run on every invocation whatever came before. Inside, the loop
        steps only when the `Stepper` says; on exit it runs free again.
        """
        self._gate.take()
        try:
            with self._step_lock:
                before = self.clock.now()
                start = (math.floor(before / epoch_s) + 1) * epoch_s
                self.arcos.skip_to(start)  # first: its physics thread must not step up to it
                self.clock.advance_to(start)
                self.model.reseed()
                self._sim_camera.renderer.reset_exposure()
                self._sim_camera.invalidate()
            self._gate.moved_clock(start - before)
            yield Stepper(self._gate, self.clock.now)
        finally:
            self._gate.release()

    # ------------------------------------------------------------------ faults
    def sever_link(self) -> None:
        """Pull the serial cable (the driver will report `LinkLost`; reconnecting fails
        until `restore_link`)."""
        self.arcos.unplug()

    def restore_link(self) -> None:
        self.arcos.plug_in()

    def freeze_camera(self, frozen: bool = True) -> None:
        self.camera.frozen = frozen

    def cover_camera(self, covered: bool = True) -> None:
        self.camera.covered = covered

    def set_stall(self, stalled: bool = True) -> None:
        """SIPs report both motors stalled (bits 0 and 8 of STALL_BUMPERS)."""
        mask = 0x0101
        a = self.arcos
        a.injected_stall_bumpers = (
            a.injected_stall_bumpers | mask if stalled else a.injected_stall_bumpers & ~mask
        )

    def press_bumpers(self, front_mask: int = 0x01) -> None:
        """SIPs report front bumpers `front_mask` (7 bits) pressed; 0 releases them."""
        a = self.arcos
        a.injected_stall_bumpers = (a.injected_stall_bumpers & 0x0101) | ((front_mask & 0x7F) << 1)

    def add_obstacle(self, x_m: float, y_m: float, radius_m: float = 0.2) -> Obstacle:
        obstacle = Obstacle(x_m, y_m, radius_m)
        with self._lock:
            self.obstacles.append(obstacle)
            self._update_solid()
        return obstacle

    def clear_obstacles(self) -> None:
        with self._lock:
            self.obstacles.clear()
            self._update_solid()

    def _update_solid(self) -> None:
        """The robot's solid things: the world's, the market's stalls when it is up, and the
        placed obstacles (caller holds `_lock`)."""
        placed = self.obstacles
        a, b = self._solid.a, self._solid.b
        if self.occluders == "market":
            from server.sim.occluders import market_stalls

            stalls, _shoppers = market_stalls(self.world, seed=self.seed)
            a, b = np.concatenate([a, stalls.a]), np.concatenate([b, stalls.b])
        self.model.obstacles = Obstacles(
            a,
            b,
            np.concatenate([self._solid.centres, [[o.x_m, o.y_m] for o in placed]])
            if placed else self._solid.centres,
            np.concatenate([self._solid.radii, [o.radius_m for o in placed]])
            if placed else self._solid.radii,
        )

    # ------------------------------------------------------------------ internals
    def _range(self, x: float, y: float, bearing: float, max_range_m: float) -> float:
        r = float(self.world.range_at(x, y, bearing, max_range_m))
        with self._lock:
            obstacles = list(self.obstacles)
        for obstacle in obstacles:
            r = min(r, ray_circle_distance(x, y, bearing, obstacle, max_range_m))
        return r

    def _build_occluders(self) -> Any:
        from server.sim.occluders import Occluders, crowd

        kind = self.occluders
        if kind == "none":
            return Occluders()
        if kind not in ("pedestrians", "market"):
            raise ValueError(f"occluders must be 'none', 'pedestrians' or 'market', got {kind!r}")
        start = self.world.routes["short"].start_pose
        walkers = crowd(self.world, 40, seed=self.seed, near=(start.x_m, start.y_m))
        return Occluders(pedestrians=walkers, market=kind == "market", market_seed=self.seed)

    def _build_camera(self, condition: str) -> Any:
        from server.formats import read_camera_model
        from server.sim.camera import SimCamera
        from server.sim.conditions import condition as lookup
        from server.sim.render import Renderer

        model = read_camera_model(self.camera_file)
        kwargs: dict[str, Any] = {}
        if self.render_options is not None:
            kwargs["options"] = self.render_options
        renderer = Renderer(
            self.world,
            model,
            lookup(condition),
            seed=self.seed,
            occluders=self._build_occluders(),
            terrain=self.terrain,
            **kwargs,
        )
        pose_fn: Callable[[], Pose2D] = self.truth
        return SimCamera(renderer, pose_fn, self.clock.now)
