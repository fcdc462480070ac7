"""`MissionRunner` on the simulator through the real stack: two routes of the plaza's
network that meet head to head at (15, 0), driven as one mission (the first forward, the
second in reverse) to the second's start; hand-over refusals and a stop."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from server.assembly import build_runtime
from server.config import Settings
from server.eval.scripted import teach_route
from server.hardware import hardware_from_sim
from server.services.mission_runner import MissionProgress, MissionRunner
from server.services.runtime import Runtime
from server.sim.conditions import TEACHING_CONDITION
from server.sim.hardware import SimHardware

pytestmark = pytest.mark.slow


@dataclass(frozen=True)
class Leg:
    route_id: int
    from_m: float
    to_m: float
    direction: str


@dataclass
class Network:
    runtime: Runtime
    sim: SimHardware
    west: int
    west_m: float
    back: int
    back_m: float


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Network]:
    db = tmp_path_factory.mktemp("missions") / "routes_db"
    sim = SimHardware(world_name="plaza", condition=TEACHING_CONDITION, time_scale=50.0)
    settings = Settings(hardware="sim", routes_db=Path(db))
    runtime = build_runtime(settings, hardware=hardware_from_sim(sim))
    runtime.start()
    try:
        taught = {}
        for name in ("west", "corner-back"):
            route = sim.world.routes[name]
            p = route.start_pose
            runtime.sim_reset(p.x_m, p.y_m, math.degrees(p.theta_rad), TEACHING_CONDITION)
            summary, _ = teach_route(runtime, name, route.waypoints)
            time.sleep(0.6)  # the scripted operator's hold on teleop lapses
            runtime.select_references(summary.route_id, 0.35, 5.0)
            taught[name] = (summary.route_id, runtime.get_route(summary.route_id).length_m)
        yield Network(runtime, sim, *taught["west"], *taught["corner-back"])
    finally:
        runtime.close()


def _at_west_start(net: Network) -> None:
    p = net.sim.world.routes["west"].start_pose
    net.runtime.sim_reset(p.x_m, p.y_m, math.degrees(p.theta_rad), TEACHING_CONDITION)
    net.sim.clock.sleep(0.5)


def test_a_mission_drives_one_route_forward_and_the_next_in_reverse_to_its_goal(
    network: Network,
) -> None:
    net = network
    _at_west_start(net)
    seen: list[MissionProgress] = []
    runner = MissionRunner(
        net.runtime,  # type: ignore[arg-type]
        [Leg(net.west, 0.0, net.west_m, "forward"), Leg(net.back, net.back_m, 0.0, "reverse")],
        on_change=seen.append,
    )
    runner.start()
    done = runner.join(300.0)
    print(f"\nmission: {done}")
    assert done.state == "completed", done.stop_reason
    assert all(i is not None for i in done.run_ids) and done.progress == 1.0
    runs = [net.runtime.get_run(i) for i in done.run_ids if i is not None]
    assert [r.direction for r in runs] == ["forward", "reverse"]
    assert all(r.state == "completed" for r in runs)
    goal = net.sim.world.routes["corner-back"].start_pose
    end = net.sim.truth()
    assert math.hypot(end.x_m - goal.x_m, end.y_m - goal.y_m) < 0.5
    assert seen[0].state == "running" and seen[-1].state == "completed"
    assert {p.leg for p in seen} >= {0, 1}


def test_a_leg_that_does_not_start_where_the_robot_is_stops_the_mission(
    network: Network,
) -> None:
    net = network
    _at_west_start(net)  # the leg below starts at the far end of corner-back
    runner = MissionRunner(
        net.runtime,  # type: ignore[arg-type]
        [Leg(net.back, net.back_m, 0.0, "reverse")],
    )
    runner.start()
    done = runner.join(60.0)
    assert done.state == "stopped"
    assert done.stop_reason is not None and "hand-over failed" in done.stop_reason
    assert done.run_ids == (None,) and not net.sim.model.moving


def test_stopping_a_mission_stops_its_run(network: Network) -> None:
    net = network
    _at_west_start(net)
    runner = MissionRunner(
        net.runtime,  # type: ignore[arg-type]
        [Leg(net.west, 0.0, net.west_m, "forward"), Leg(net.back, net.back_m, 0.0, "reverse")],
    )
    runner.start()
    deadline = time.monotonic() + 30.0
    while runner.progress.run_ids[0] is None and time.monotonic() < deadline:
        time.sleep(0.05)
    net.sim.clock.sleep(2.0)
    runner.stop()
    done = runner.join(30.0)
    assert done.state == "stopped" and done.stop_reason is not None
    assert done.run_ids[1] is None  # the second leg never started
    first = net.runtime.get_run(done.run_ids[0])  # type: ignore[arg-type]
    assert first.state == "stopped"
    assert net.runtime.status().mode == "idle"
