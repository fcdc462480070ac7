"""Collisions: the footprint against walls and posts, the robot stopped by them, and the
bumpers and stall reported through the real P3-AT driver."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.types import Pose2D
from server.drivers.p3at.driver import P3atRobot
from server.sim.arcos_server import ArcosServer
from server.sim.clock import SimClock
from server.sim.collision import (
    HALF_LENGTH_M,
    HALF_WIDTH_M,
    Contact,
    ContactChecker,
    Obstacles,
    world_obstacles,
)
from server.sim.robot_model import SimRobotModel
from server.sim.world import build_world

DT = 0.01


def wall(x0: float, y0: float, x1: float, y1: float) -> Obstacles:
    return Obstacles(np.array([[x0, y0]]), np.array([[x1, y1]]), np.zeros((0, 2)), np.zeros(0))


def post(x: float, y: float, r: float) -> Obstacles:
    return Obstacles(np.zeros((0, 2)), np.zeros((0, 2)), np.array([[x, y]]), np.array([r]))


def test_known_contacts_and_their_bumper_segments() -> None:
    at_origin = Pose2D(0.0, 0.0, 0.0)
    assert wall(0.35, -1, 0.35, 1).contact(at_origin) is None  # 4 cm ahead of the front
    assert wall(0.30, -1, 0.30, 1).contact(at_origin) == Contact(front=True, segment=2)
    assert wall(-0.30, -1, -0.30, 1).contact(at_origin) == Contact(front=False, segment=2)
    # a post at the front-left corner presses the leftmost front segment
    assert post(0.35, 0.28, 0.06).contact(at_origin) == Contact(front=True, segment=0)
    # at the rear-left corner: seen looking out of the rear, the robot's left is the right
    assert post(-0.35, 0.28, 0.06).contact(at_origin) == Contact(front=False, segment=4)
    assert post(0.0, 0.40, 0.10).contact(at_origin) is None  # 4.75 cm beside
    # the same wall seen from a robot turned by 90 degrees is beside it, then ahead of it
    turned = Pose2D(0.0, 0.0, math.pi / 2)
    assert wall(0.30, -1, 0.30, 1).contact(turned) is None
    assert wall(-1, 0.30, 1, 0.30).contact(turned) == Contact(front=True, segment=2)


def _segments_cross(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    def orient(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> float:
        return float((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    return d1 * d2 <= 0 and d3 * d4 <= 0


def _oracle(p: np.ndarray, q: np.ndarray) -> bool:
    """Segment p -> q (body frame) touches the rectangle: an end inside, or it crosses an edge."""
    lx, ly = HALF_LENGTH_M, HALF_WIDTH_M
    if any(abs(e[0]) <= lx and abs(e[1]) <= ly for e in (p, q)):
        return True
    corners = [np.array(c) for c in ((lx, ly), (-lx, ly), (-lx, -ly), (lx, -ly))]
    return any(_segments_cross(p, q, corners[i], corners[(i + 1) % 4]) for i in range(4))


@given(
    coords=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
    theta=st.floats(-math.pi, math.pi),
)
@settings(max_examples=300, deadline=None)
def test_wall_contact_agrees_with_an_edge_crossing_oracle(
    coords: list[float], theta: float
) -> None:
    x0, y0, x1, y1 = coords
    c, s = math.cos(theta), math.sin(theta)
    # the wall in the world; the oracle works in the body frame of a robot turned by theta
    world = wall(x0, y0, x1, y1)
    body = np.array([[c, s], [-s, c]])
    p, q = body @ np.array([x0, y0]), body @ np.array([x1, y1])
    assert (world.contact(Pose2D(0.0, 0.0, theta)) is not None) == _oracle(p, q)


def test_the_cached_checker_answers_as_the_whole_world_does() -> None:
    world = build_world("campus", 0)
    obstacles = world_obstacles(
        world.walls.a, world.walls.b, world.billboards.pos, world.billboards.radius
    )
    checker = ContactChecker(obstacles)
    rng = np.random.default_rng(0)
    x, y, th = 7.4, 0.0, math.pi / 2
    hits = 0
    for _ in range(3000):  # a random walk that bumps into things
        th += rng.normal(0.0, 0.3)
        x, y = x + 0.1 * math.cos(th), y + 0.1 * math.sin(th)
        pose = Pose2D(x, y, th)
        want = obstacles.contact(pose)
        assert checker.contact(pose) == want
        hits += want is not None
    assert hits > 50


def test_driving_into_a_campus_wall_stops_the_robot_and_it_backs_out() -> None:
    # the example: teaching north from (7.4, 0) on the campus ran into a wall
    world = build_world("campus", 0)
    obstacles = world_obstacles(
        world.walls.a, world.walls.b, world.billboards.pos, world.billboards.radius
    )
    model = SimRobotModel(
        world, pose=Pose2D(7.4, 0.0, math.pi / 2), obstacles=obstacles, encoder_noise_m=0.0
    )
    model.command(0.5, 0.0)
    poses, odometry = [], []
    for _ in range(round(60.0 / DT)):
        state = model.step(DT)
        poses.append(state.truth)
        odometry.append(state.odometry)
    ahead = world.range_at(7.4, 0.0, math.pi / 2, 100.0)
    assert ahead < 25.0  # there is something within 60 s at 0.5 m/s
    last = poses[-1]
    assert last.y_m == pytest.approx(ahead - HALF_LENGTH_M, abs=0.02)  # short of it, never in
    assert all(p.y_m <= ahead - HALF_LENGTH_M + 1e-9 for p in poses)
    assert model.state.stalled and model.state.contact == Contact(front=True, segment=2)
    assert model.state.v_mps == 0.0
    assert odometry[-500] == odometry[-1]  # stalled wheels: the encoders stand still
    model.command(-0.3, 0.0)
    for _ in range(round(2.0 / DT)):
        model.step(DT)
    assert model.state.contact is None and not model.state.stalled
    assert model.truth.y_m < last.y_m - 0.3


def test_a_robot_placed_inside_a_post_may_drive_out() -> None:
    model = SimRobotModel(pose=Pose2D(0.0, 0.0, 0.0), obstacles=post(0.0, 0.0, 0.1))
    model.command(0.4, 0.0)
    for _ in range(round(5.0 / DT)):
        model.step(DT)
    assert model.truth.x_m > 1.0 and model.state.contact is None
    model.command(-0.4, 0.0)  # and once out, it cannot drive back in
    for _ in range(round(6.0 / DT)):
        model.step(DT)
    assert model.truth.x_m >= 0.1 + HALF_LENGTH_M - 1e-9


def test_the_bumpers_and_the_stall_reach_the_driver_and_clear_when_backing_off() -> None:
    clock = SimClock(2.0)
    model = SimRobotModel(pose=Pose2D(0.0, 0.0, 0.0), obstacles=wall(1.0, -2, 1.0, 2))
    server = ArcosServer(model, clock_fn=clock.now, time_scale=2.0)
    port = server.serve_tcp()
    server.start()
    bot = P3atRobot(f"socket://127.0.0.1:{port}", close_delay_s=0.02)
    bot.open()
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not bot.state().bumpers:
            bot.set_velocity(0.4, 0.0)
            time.sleep(0.05)
        state = bot.state()
        # the middle front segment: bit 9 + 2 of the SIP word, bit 7 + 2 of the driver's mask
        assert state.bumpers == 1 << 9 and state.stalled
        assert model.truth.x_m == pytest.approx(1.0 - HALF_LENGTH_M, abs=0.02)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (bot.state().bumpers or bot.state().stalled):
            bot.set_velocity(-0.2, 0.0)
            time.sleep(0.05)
        assert bot.state().bumpers == 0 and not bot.state().stalled
        for _ in range(20):
            bot.set_velocity(-0.2, 0.0)
            time.sleep(0.05)
        assert model.truth.x_m < 1.0 - HALF_LENGTH_M - 0.05
    finally:
        bot.close()
        server.stop()


def test_the_market_stalls_are_solid_while_the_market_is_up() -> None:
    from server.sim.conditions import TEACHING_CONDITION
    from server.sim.hardware import SimHardware
    from server.sim.occluders import market_stalls

    sim = SimHardware(condition=TEACHING_CONDITION, time_scale=10.0)
    try:
        walls = sim.world.walls.count
        stalls = market_stalls(sim.world, seed=sim.seed)[0]
        assert sim.model.obstacles.a.shape[0] == walls
        sim.set_occluders("market")
        assert sim.model.obstacles.a.shape[0] == walls + stalls.count > walls
        # a robot turned to face a stall's wall from 0.5 m stops short of it
        mid = (stalls.a[0] + stalls.b[0]) / 2
        normal = stalls.normal[0]
        start = mid + 0.8 * normal
        facing = math.atan2(-normal[1], -normal[0])
        sim.model.reset(Pose2D(float(start[0]), float(start[1]), facing))
        sim.model.command(0.3, 0.0)
        for _ in range(round(5.0 / DT)):
            sim.model.step(DT)
        assert sim.model.state.contact is not None and sim.model.state.contact.front
        sim.set_occluders("none")
        assert sim.model.obstacles.a.shape[0] == walls
    finally:
        sim.close()
