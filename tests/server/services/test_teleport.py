"""A simulator teleport (`Runtime.sim_reset`) voids what was sensed before it: a tick that
began sensing at the old place gives neither teaching nor a run its frame (the race that
put the previous route's last view into the next route's first reference)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from server.assembly import build_runtime
from server.config import Settings
from server.hardware import hardware_from_sim
from server.services.control import Tick
from server.services.runtime import Runtime
from server.sim.conditions import TEACHING_CONDITION
from server.sim.hardware import SimHardware


@pytest.fixture
def runtime(tmp_path: Path) -> Iterator[Runtime]:
    sim = SimHardware(world_name="plaza", condition=TEACHING_CONDITION, time_scale=50.0)
    rt = build_runtime(
        Settings(hardware="sim", routes_db=tmp_path / "routes_db"), hardware=hardware_from_sim(sim)
    )
    rt.start()
    yield rt
    rt.close()


def _until(ok: Callable[[], bool], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not ok():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_a_tick_sensed_before_a_teleport_records_no_teaching_frame(runtime: Runtime) -> None:
    before = runtime.control.scene_epoch
    runtime.sim_reset(5.0, 0.0, 0.0, TEACHING_CONDITION)
    assert runtime.control.scene_epoch == before + 1
    _until(lambda: runtime.control.robot_state is not None)
    route_id = runtime.teach_start("teleport")
    teach = runtime.activity.teach
    assert teach is not None
    _until(lambda: teach.progress().frames >= 1)  # the loop's own first frame; then it rests
    state = runtime.control.robot_state
    assert state is not None
    frames = teach.progress().frames
    moved = replace(state, x_m=state.x_m + 1.0, left_m=state.left_m + 1.0,
                    right_m=state.right_m + 1.0)
    old = Tick(
        t_s=runtime.hardware.clock.now(), frame=None,
        panorama=np.full((70, 360), 7, np.uint8), state=moved, truth=None,
        camera_error=None, link_error=None, since_new_frame_s=0.0, scene_epoch=before,
    )
    runtime._on_tick(old)
    assert teach.progress().frames == frames  # the old place's frame was not taken
    runtime._on_tick(replace(old, scene_epoch=before + 1))
    assert teach.progress().frames >= frames + 1  # the same tick after the teleport is
    runtime.teach_stop()
    assert runtime.get_route(route_id).frames >= frames + 1
