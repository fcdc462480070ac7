"""The live view: a real viser server fed from a real Telemetry, without a browser."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from core.navigator import StepDiagnostics
from server.services.telemetry import Telemetry
from server.viz import (
    LiveView,
    RouteGeometry,
    belief_curve,
    icc_curves,
    nav_summary,
    relative_pose,
)


def _diagnostics(shift: float = 4.0) -> StepDiagnostics:
    lags = np.arange(-38.0, 39.0)
    curves = np.stack([np.exp(-((lags - shift) ** 2) / 30.0), np.exp(-((lags + 2) ** 2) / 60.0)])
    return StepDiagnostics(
        belief=np.array([0.1, 0.6, 0.3]),
        state_distances_m=np.array([1.0, 1.07, 1.14]),
        ref_indices=np.array([3, 4]),
        icc_curves=curves.astype(np.float32),
        lags_deg=lags,
        peak_scores=np.array([0.9, 0.8]),
        peak_shifts_deg=np.array([shift, -2.0]),
        ref_a=3,
        ref_b=4,
        u=0.25,
        theta_a_rad=math.radians(shift),
        theta_b_rad=math.radians(-2.0),
        var_a_rad2=1e-4,
        var_b_rad2=1e-4,
        gate_a=True,
        gate_b=False,
        observed=True,
        theta_delta_rad=math.radians(2.5),
        theta_var_rad2=1e-4,
        sharp_turn=False,
        distance_m=1.07,
        concentration=0.9,
        best_score=0.9,
    )


def _wait(predicate: Any, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def view() -> Iterator[tuple[LiveView, Telemetry]]:
    telemetry = Telemetry()
    trail = np.column_stack([np.linspace(0.0, 3.0, 31), np.zeros(31), np.zeros(31)])
    geometry = RouteGeometry(trail_xy=trail, references_xy=trail[::10, :2], world_frame=True)
    live = LiveView(telemetry, route_geometry=lambda route_id: geometry, rate_hz=30.0)
    live.start()
    yield live, telemetry
    live.stop()


def test_icc_and_belief_extraction_from_step_diagnostics() -> None:
    diag = _diagnostics()
    x, ys, labels = icc_curves(diag)  # type: ignore[misc]
    assert len(ys) == 2 and x[0] == -38.0 and len(x) == len(ys[0]) == 77
    assert float(x[int(np.argmax(ys[0]))]) == 4.0
    assert labels == ["ref 3 (A)", "ref 4 (B)"]
    dist, prob = belief_curve(diag)  # type: ignore[misc]
    assert list(dist) == [1.0, 1.07, 1.14] and prob.argmax() == 1
    assert icc_curves({"icc_curves": None}) is None
    assert belief_curve({}) is None


def test_the_summary_shows_the_parallax_term_only_when_it_is_on() -> None:
    off = nav_summary({"progress": 0.5, "diagnostics": _diagnostics()})
    assert "θδ** +2.5°" in off and "parallax" not in off
    on = dataclasses.replace(_diagnostics(), parallax_rad=math.radians(-1.25))
    assert "**parallax** -1.2°" in nav_summary({"progress": 0.5, "diagnostics": on})


def test_the_summary_shows_the_steering_bias_only_when_there_is_one() -> None:
    off = nav_summary({"progress": 0.5, "diagnostics": _diagnostics()})
    assert "bias" not in off
    on = dataclasses.replace(_diagnostics(), steer_bias_radpm=math.radians(3.456))
    assert "**bias** +3.46°/m" in nav_summary({"progress": 0.5, "diagnostics": on})


def test_relative_pose_is_the_inverse_transform() -> None:
    x, y, th = relative_pose((1.0, 2.0, math.pi / 2), 1.0, 3.0, math.pi / 2)
    assert (x, y, th) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_published_state_reaches_the_viser_handles(view: tuple[LiveView, Telemetry]) -> None:
    live, telemetry = view
    assert live.port > 0 and live.server.get_host() == "127.0.0.1"
    telemetry.publish("status", {"mode": "repeating", "localisation_confidence": 0.8})
    panorama = (np.arange(70 * 360) % 251).astype(np.uint8).reshape(70, 360)
    telemetry.publish("panorama", panorama)
    telemetry.publish("references", {"a": panorama[:, :200], "b": panorama[:, 100:300]})
    telemetry.publish("run", {"id": 1, "route_id": 7, "state": "running", "progress": 0.1})
    for k in range(5):
        pose = {"x_m": 0.1 * k, "y_m": 0.02 * k, "theta_rad": 0.1}
        telemetry.publish("pose", {"t_s": k, "odom": pose, "truth": pose})
        telemetry.publish(
            "nav", {"t_s": float(k), "progress": 0.1, "diagnostics": _diagnostics(4.0 + k)}
        )
        time.sleep(0.06)
    assert _wait(lambda: live._icc_series_n == 2)
    assert _wait(lambda: tuple(live._robot.position[:2]) == pytest.approx((0.4, 0.08)))
    shown = live._img_current.image
    assert shown.shape == (70, 360, 3) and int(shown[0, 100, 0]) == int(panorama[0, 100])
    assert live._refs.visible and len(live._refs.points) == 4
    # the straight 31-pose taught trail is drawn simplified: one segment, end to end
    taught = live._teach._tail.points
    assert taught.shape == (1, 2, 3) and taught[0, :, 0].tolist() == [0.0, 3.0]
    assert "progress" in live._summary.content and "A/B" in live._summary.content
    icc_data = live._icc.data
    assert len(icc_data) == 3 and float(icc_data[0][int(np.argmax(icc_data[1]))]) == 8.0
    assert len(live._theta) >= 2 and live._theta[-1][1] == pytest.approx(2.5)
    assert live.errors == 0
    # A and B moving on does not rebuild the plot (stable series), the summary names them
    series = live._icc.series
    moved = dataclasses.replace(_diagnostics(), ref_a=4, ref_b=5)
    telemetry.publish("nav", {"t_s": 9.0, "progress": 0.2, "diagnostics": moved})
    assert _wait(lambda: "A/B** 4/5" in live._summary.content)
    assert live._icc.series is series and live._icc_labels[1] == "ref 4 (A)"


def test_a_failing_payload_never_stops_the_publisher(view: tuple[LiveView, Telemetry]) -> None:
    live, telemetry = view
    telemetry.publish("status", {"mode": "repeating"})
    telemetry.publish("pose", {"odom": {"x_m": "garbage"}})
    telemetry.publish("nav", {"diagnostics": {"icc_curves": [[1, 2], [3]]}})  # ragged
    telemetry.publish("references", {"a": object()})
    ticks = live.ticks
    assert _wait(lambda: live.ticks > ticks + 3)
    pose = {"x_m": 1.0, "y_m": 2.0, "theta_rad": 0.0}
    telemetry.publish("pose", {"odom": pose, "truth": pose})
    assert _wait(lambda: tuple(live._robot.position[:2]) == pytest.approx((1.0, 2.0)))
