"""The teaching session records moving frames into the real store, and none once closed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.drivers.base import RobotState
from server.services.params import ServiceParams
from server.services.teach import TeachSession
from server.store import RouteStore


def at(x_m: float) -> RobotState:
    return RobotState(
        stamp_s=x_m,
        x_m=x_m,
        y_m=0.0,
        theta_rad=0.0,
        left_m=x_m,
        right_m=x_m,
        v_mps=0.5,
        omega_radps=0.0,
        battery_v=13.0,
        motors_enabled=True,
    )


def test_frames_are_recorded_while_moving_and_never_after_close(tmp_path: Path) -> None:
    store = RouteStore(tmp_path / "retrace.sqlite")
    route_id = store.create_route("close race")
    session = TeachSession(store, route_id, "close race", 0.0, ServiceParams())
    panorama = np.full((70, 360), 128, np.uint8)

    assert session.offer(0.0, panorama, at(0.0))
    assert not session.offer(0.1, panorama, at(0.0))  # did not move: nothing recorded
    assert session.offer(0.2, panorama, at(0.05))
    session.close()
    assert not session.offer(0.3, panorama, at(0.10))  # offered after teach_stop began

    record = store.finish_route(route_id)
    assert record.frames == session.progress().frames == 2
    assert np.allclose(store.teach_frames(route_id).poses[:, 0], [0.0, 0.05])
    store.close()
